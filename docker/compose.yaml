# The stack split over one ROS domain: `robot` next to the arm, `inference` on an NVIDIA GPU, on one
# machine or two. From the repository root (docker/README.md has more):
#   docker compose -f docker/compose.yaml build
#   docker compose -f docker/compose.yaml up robot        # robot computer
#   docker compose -f docker/compose.yaml up inference    # GPU machine
# Both sides must agree on ROS_DOMAIN_ID (and the RMW); export it before `up` on each machine.

x-ros-env: &ros-env
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-42}
  RMW_IMPLEMENTATION: rmw_fastrtps_cpp
  # SUBNET (Jazzy's default) lets discovery reach the other machine; LOCALHOST would not.
  ROS_AUTOMATIC_DISCOVERY_RANGE: ${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}
  # Unicast peers (the other machine's address) where the network drops multicast.
  ROS_STATIC_PEERS: ${ROS_STATIC_PEERS:-}

x-ros-host: &ros-host
  # DDS discovers by UDP multicast, which Docker's bridge network does not carry between hosts.
  network_mode: host
  # Host networking makes every container on a machine look like one host to Fast DDS, so it uses
  # shared memory between them: they need the same /dev/shm (also far larger than Docker's 64 MB
  # default, which camera frames outgrow) and one PID namespace (Fast DDS GUIDs contain the PID).
  ipc: host
  pid: host

services:
  robot:
    <<: *ros-host
    image: ssm-vla:robot
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      <<: *ros-env
    # Our nodes open no devices; the drivers next to them do. Privileged because USB cameras and
    # USB-CAN adapters re-enumerate (a fixed `devices:` list of /dev/video* goes stale), and because
    # bringing can0 up needs CAP_NET_ADMIN. can0 itself is a network interface, not a /dev node:
    # host networking is what makes it visible.
    privileged: true
    # The executor's 200 Hz control loop runs SCHED_FIFO (docs/EXECUTION.md, "Timing"): every thread of
    # its process, DDS receive threads included, via chrt; privileged already grants CAP_SYS_NICE.
    ulimits:
      rtprio: 99
    # graph.py has no profile without the policy yet, so the two robot-side nodes are started here;
    # a split-deployment profile would let this be `ros2 launch ... profile:=robot` like the image's
    # CMD. As in the launch file, one node exiting stops the other. STOCK_DRIVER_LAUNCH=true does
    # what the launch argument stock_driver_launch:=true does.
    command:
      - bash
      - -c
      - |
        trap 'trap "" INT TERM; kill -TERM 0; wait; exit 0' INT TERM
        remap=()
        if [ "${STOCK_DRIVER_LAUNCH:-false}" = true ]; then
          remap=(-r joint_ctrl_single:=/joint_states)
        fi
        ros2 run ssm_vla_policy camera_ingest &
        chrt -f 50 ros2 run ssm_vla_policy executor --ros-args -p cycle_trigger:=timer \
          -p realtime_priority:=60 "$${remap[@]}" &
        wait -n
        status=$$?
        echo "robot: a node exited (status $$status), stopping the other" >&2
        trap "" INT TERM
        kill -TERM 0
        wait
        exit "$$status"

  inference:
    <<: *ros-host
    image: ssm-vla:inference
    build:
      context: ..
      dockerfile: docker/Dockerfile.gpu
      # Builds `robot` first and uses its image as the base.
      args:
        BASE_IMAGE: robot_base
      additional_contexts:
        robot_base: service:robot
    environment:
      <<: *ros-env
    volumes:
      - ${CHECKPOINT_DIR:-../runs}:/checkpoints:ro
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    command:
      - ros2
      - run
      - ssm_vla_policy
      - policy_node
      - --ros-args
      - -p
      - device:=cuda:0
      - -p
      - checkpoint:=${CHECKPOINT:-/checkpoints/run}
