# The robot cell, in ROS 2 params-file form (`--ros-args --params-file`): edit a copy of this file, not Python.
#
#   ssm-vla launch --profile robot --cell-params /path/to/my_cell.yaml
#   ros2 launch ssm_vla_policy ssm_vla.launch.py profile:=robot cell_params:=/path/to/my_cell.yaml
#
# The robot profile loads this file (installed as share/ssm_vla_policy/config/robot.yaml) unless given another;
# the sim profile runs the suite's own cell, which is what this file ships: the values below are the code's
# defaults (tests/test_cell_params.py keeps them equal). The graph's own choices (sim time, lock-step, the
# checkpoint, the camera size a checkpoint needs) are passed after this file and win.

/**:  # every node that declares these: the executor refuses chunks outside the box, the policy keeps its inside
  ros__parameters:
    workspace_x: [0.05, 0.55]  # TCP x range, m, base_link
    workspace_y: [-0.45, 0.45]  # TCP y range, m
    workspace_z_min: 0.02  # the table top, m
    workspace_z_max: 0.55

executor:
  ros__parameters:
    velocity_scale: 1.0  # fraction of the firmware/URDF joint speed limits, in [0.01, 1]
    joint_margin_rad: 0.02  # commands stay this far inside the joint limits
    workspace_tolerance_m: 0.003  # a command's TCP may pass this far outside the box (a stop's overshoot) before e-stop

camera_ingest:
  ros__parameters:
    cameras: [scene, wrist]  # the camera set (ssm_vla/interface.py): a static scene camera and the wrist camera
    source: topics  # 'topics': camera drivers' image topics (RealSense, usb_cam); 'opencv': local devices
    opencv_devices: ["0", "1"]  # source=opencv: one per camera, an index or a path/URL
    rate_hz: 10.0  # observations per second: the rate the policy was trained at
    # identical colour frames in a row that make a camera count as frozen (its frames dropped): 0 is off, as the
    # sim needs (it renders a still scene identically); real sensors never repeat a frame, so set e.g. 30 here
    frozen_after_frames: 0
