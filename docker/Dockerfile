# syntax=docker/dockerfile:1
# Robot computer image: apt ROS 2 Jazzy, the pinned Python stack with CPU torch, the workspace built
# with colcon. Build from the repository root (BuildKit is needed for the cache mounts):
#   docker build -f docker/Dockerfile -t ssm-vla:robot .
# docker/README.md has the rest.

# Overridable so a build can pin the base image by digest.
ARG ROS_IMAGE=ros:jazzy
FROM ${ROS_IMAGE}

# PyTorch's CPU wheel index. A CUDA index here builds the same image with CUDA torch in one go
# (smaller than Dockerfile.gpu, which keeps the CPU build in a lower layer).
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# ROS comes from apt, never from the ros-jazzy-* wheels that `make setup` uses. Most of this list is
# already in ros:jazzy (ros-base); naming it keeps the image right if the base tag changes variant.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      build-essential cmake python3-dev python3-pip python3-venv \
      python3-colcon-common-extensions \
      ros-jazzy-ament-cmake ros-jazzy-ament-index-python \
      ros-jazzy-rosidl-default-generators ros-jazzy-rosidl-default-runtime \
      ros-jazzy-rclpy ros-jazzy-rmw-fastrtps-cpp \
      ros-jazzy-launch ros-jazzy-launch-ros ros-jazzy-ros2launch ros-jazzy-ros2run \
      ros-jazzy-common-interfaces ros-jazzy-diagnostic-msgs ros-jazzy-std-srvs ros-jazzy-tf2-msgs \
 && rm -rf /var/lib/apt/lists/*

# Python deps go into a venv, not into the system Python with PIP_BREAK_SYSTEM_PACKAGES: pip can then
# install the pinned numpy, PyYAML, setuptools... next to Ubuntu's copies instead of failing to
# uninstall files apt owns. --system-site-packages keeps what apt ROS imports (empy, lark,
# catkin_pkg, colcon itself) visible; rclpy and the message packages come through PYTHONPATH once
# /opt/ros/jazzy is sourced.
RUN /usr/bin/python3 -m venv --system-site-packages /opt/venv
# /opt/ros/jazzy/bin/ros2 runs /usr/bin/python3 whatever PATH says, and `ros2 launch` imports our
# launch file and through it ssm_vla: PYTHONPATH gives that interpreter the venv's packages too.
# (python3.12: Ubuntu 24.04, the base of every Jazzy image.)
ENV VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH \
    PYTHONPATH=/opt/venv/lib/python3.12/site-packages \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# constraints.txt stays the one place versions live. Its ros-*, colcon and message lines are inert
# here: a constraint only pins what something asks for, and nothing below asks for them.
COPY constraints.txt /opt/ssm-vla/constraints.txt

# torch alone from the PyTorch index (--no-deps: that index need not carry our pinned versions of
# torch's dependencies); the next step resolves those from the default index. 2.13.0+cpu satisfies
# the torch==2.13.0 pin.
RUN --mount=type=cache,target=/root/.cache/pip \
    pip install --no-deps --index-url "${TORCH_INDEX_URL}" \
      "$(grep -x 'torch==.*' /opt/ssm-vla/constraints.txt)"

# The non-ROS part of requirements.txt, minus the test tools.
RUN --mount=type=cache,target=/root/.cache/pip \
    pip install -c /opt/ssm-vla/constraints.txt \
      torch numpy pyyaml tqdm safetensors setuptools \
      pybullet pin ruckig opencv-python-headless rosbags

# Not editable: the image must not depend on a source tree. No build isolation, as in the Makefile:
# the pinned setuptools is already here.
COPY models /opt/ssm-vla/models
RUN pip install --no-deps --no-build-isolation /opt/ssm-vla/models

WORKDIR /ws
COPY ros2_ws/src /ws/src
# colcon runs each setup.py with its own interpreter, and that interpreter becomes the shebang of
# every node executable: run it with the venv's python3 so the nodes get the venv proper. PYTHONPATH
# alone is not enough for them: pinocchio's wheel, for one, is found through a .pth file, and .pth
# files are read only in site directories.
RUN source /opt/ros/jazzy/setup.bash \
 && python3 "$(command -v colcon)" build \
      --event-handlers console_cohesion+ \
      --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE=/opt/venv/bin/python3 \
 && rm -rf build log

# Fail the build, not the robot: doctor imports everything the nodes need; the round trip goes
# through apt's sensor_msgs C code (built against Ubuntu's numpy 1.x) under the pinned numpy 2; and
# --show-args loads the launch file under /usr/bin/python3, as `ros2 launch` will.
RUN source /ws/install/setup.bash \
 && ssm-vla doctor \
 && python3 -c 'from rclpy.serialization import serialize_message as s, deserialize_message as d; \
from ssm_vla_msgs.msg import CameraFrame, Observation; \
m = d(s(Observation(cameras=[CameraFrame(name="scene")])), Observation); \
assert m.cameras[0].name == "scene" and len(m.cameras[0].info.k) == 9' \
 && ros2 launch --show-args ssm_vla_policy ssm_vla.launch.py > /dev/null

# For `docker exec` shells, which skip the entrypoint.
RUN echo 'source /ws/install/setup.bash' >> /root/.bashrc

COPY --chmod=755 docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "ssm_vla_policy", "ssm_vla.launch.py", "profile:=robot"]
