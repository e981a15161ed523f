"""Names the whole stack agrees on: topics, the camera set, the Piper driver's joint names, and
the one reader of a joint state by those names (joint_positions).

One source of truth: ROS nodes, the launcher, the recorder and the bag readers in this package all
take these names from here. Topic names are relative (no leading slash) so that a namespace or a
remapping moves a whole robot's graph at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# The AgileX Piper driver (piper_ros, piper_ctrl_single_node) reports and accepts these names;
# position of "gripper" is the finger opening in metres.
ARM_JOINT_NAMES: tuple[str, ...] = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
GRIPPER_JOINT_NAME = "gripper"
DRIVER_JOINT_NAMES: tuple[str, ...] = ARM_JOINT_NAMES + (GRIPPER_JOINT_NAME,)

# The camera set: a static scene camera and a camera on the wrist (link6).
CAMERA_NAMES: tuple[str, ...] = ("scene", "wrist")
# Encoding of each image stream (CameraFrame.msg): colour 3 x uint8, depth float32 metres.
CAMERA_ENCODINGS: dict[str, str] = {"rgb": "rgb8", "depth": "32FC1"}


DRIVER_PERIOD_S = 0.005  # the Piper driver's joint-state and command stream runs at 200 Hz (so does the sim)


@dataclass(frozen=True)
class DriverTopics:
    """The real Piper driver's interface, which the PyBullet bridge reproduces exactly."""

    joint_states: str = "joint_states_single"  # sensor_msgs/JointState, 200 Hz
    joint_command: str = "joint_ctrl_single"  # sensor_msgs/JointState; stock launch remaps it to /joint_states
    end_pose: str = "end_pose"  # geometry_msgs/Pose (firmware FK; not the description's tool frame)
    enable: str = "enable_flag"  # std_msgs/Bool
    arm_status: str = "arm_status"  # piper_msgs/PiperStatusMsg: the firmware's status, from the driver's loop
    joint_states_feedback: str = "joint_states_feedback"  # sensor_msgs/JointState, as joint_states
    joint_ctrl: str = "joint_ctrl"  # sensor_msgs/JointState: the targets the driver last sent, read back


@dataclass(frozen=True)
class StackTopics:
    """Topics and services of the SSM-VLA nodes."""

    observation: str = "observation"  # ssm_vla_msgs/Observation
    action_chunk: str = "action_chunk"  # ssm_vla_msgs/ActionChunk
    chunk_receipts: str = "chunk_receipts"  # std_msgs/Header, stamp = a chunk the executor received (lock-step sims)
    planned_trajectory: str = "planned_trajectory"  # trajectory_msgs/JointTrajectory: the executor's joint targets
    estop_service: str = "estop"  # std_srvs/srv/Trigger: latch the executor's e-stop
    release_estop_service: str = "release_estop"  # std_srvs/srv/Trigger
    go_home_service: str = "go_home"  # std_srvs/srv/Trigger: a slow move to the home posture
    latent_plan: str = "latent_plan"  # ssm_vla_msgs/LatentPlan
    policy_status: str = "policy_status"  # ssm_vla_msgs/PolicyStatus
    instruction: str = "instruction"  # std_msgs/String
    episode_status: str = "episode_status"  # ssm_vla_msgs/EpisodeStatus
    sim_status: str = "sim_status"  # ssm_vla_msgs/SimStatus: the simulator's real-time factor and scripted expert
    diagnostics: str = "/diagnostics"  # diagnostic_msgs/DiagnosticArray (absolute, as ROS tools expect)
    # The robot model, as robot_state_publisher publishes it: std_msgs/String (URDF, latched), and the frame tree
    # as tf2_msgs/TFMessage (absolute, as tf2 listeners expect)
    robot_description: str = "robot_description"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    set_instruction_service: str = "set_instruction"  # ssm_vla_msgs/srv/SetInstruction
    pause_policy_service: str = "pause_policy"  # std_srvs/srv/SetBool: true pauses (no chunks), false resumes
    # The policy's VisualCoT: its predicted next frame of the scene camera (rgb8; 32FC1 metres), for viewers
    visual_cot_rgb: str = "policy/visual_cot/color/image_raw"
    visual_cot_depth: str = "policy/visual_cot/depth/image_raw"
    reset_episode_service: str = "reset_episode"  # ssm_vla_msgs/srv/ResetEpisode
    start_recording_service: str = "start_recording"  # ssm_vla_msgs/srv/StartRecording (recorder)
    stop_recording_service: str = "stop_recording"  # ssm_vla_msgs/srv/StopRecording (recorder)


DRIVER = DriverTopics()
STACK = StackTopics()


def camera_topic(camera: str, stream: str) -> str:
    """Topic of one camera stream, following the image_pipeline layout.

    stream is "rgb" (sensor_msgs/Image rgb8), "depth" (sensor_msgs/Image 32FC1, metres) or
    "rgb_info"/"depth_info" (sensor_msgs/CameraInfo).
    """
    if camera not in CAMERA_NAMES:
        raise ValueError(f"unknown camera {camera!r}; the camera set is {', '.join(CAMERA_NAMES)}")
    paths = {
        "rgb": "color/image_raw",
        "rgb_info": "color/camera_info",
        "depth": "depth/image_raw",
        "depth_info": "depth/camera_info",
    }
    if stream not in paths:
        raise ValueError(f"unknown camera stream {stream!r}; expected one of {', '.join(paths)}")
    return f"cameras/{camera}/{paths[stream]}"


def observation_topic(camera: str, stream: str) -> str:
    """Topic where camera_ingest republishes one camera's images as they went into the Observation
    (cropped and resized, rgb8 / 32FC1 metres), for viewers: same layout as camera_topic, under
    observation/ instead of cameras/."""
    return "observation/" + camera_topic(camera, stream).removeprefix("cameras/")


class JointStateError(ValueError):
    """A joint state that does not give one finite position for each wanted joint."""


def joint_positions(state, names: Sequence[str] = DRIVER_JOINT_NAMES) -> np.ndarray:
    """Positions of `names`, in that order, from a sensor_msgs/JointState: an rclpy message or a
    rosbags-deserialised one (anything with `.name` and `.position` sequences).

    Looked up by name, as the message's order is not part of the driver's interface. Raises
    JointStateError, its message beginning "joint state", when a wanted joint is missing or named
    twice, when there are fewer positions than names, or when a wanted position is NaN/Inf.
    """
    given = list(state.name)
    index = {name: i for i, name in enumerate(given)}
    missing = [n for n in names if n not in index]
    if missing:
        raise JointStateError(f"joint state without {', '.join(missing)}")
    twice = [n for n in names if given.count(n) > 1]
    if twice:  # which of the positions is meant is anyone's guess
        raise JointStateError(f"joint state names {', '.join(twice)} more than once")
    # The message's arrays are parallel: with positions missing, none of them can be trusted to line up.
    if len(state.position) < len(given):
        raise JointStateError(f"joint state with {len(state.position)} positions for {len(given)} names")
    values = np.asarray(state.position, dtype=float)[[index[n] for n in names]]
    bad = ~np.isfinite(values)
    if bad.any():
        listed = ", ".join(f"{n}={v}" for n, v, b in zip(names, values, bad) if b)
        raise JointStateError(f"joint state with NaN/Inf positions: {listed}")
    return values
