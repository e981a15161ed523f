"""What the recorder records: the stack's topics and the cameras', by name with their message types. ROS-free."""

from __future__ import annotations

from ssm_vla.interface import CAMERA_NAMES, DRIVER, STACK, camera_topic

# The stack's recorded set: what a demonstration needs to be replayed and trained on.
STACK_TOPICS = {
    STACK.observation: "ssm_vla_msgs/msg/Observation",
    DRIVER.joint_states: "sensor_msgs/msg/JointState",
    DRIVER.joint_command: "sensor_msgs/msg/JointState",
    STACK.action_chunk: "ssm_vla_msgs/msg/ActionChunk",
    STACK.episode_status: "ssm_vla_msgs/msg/EpisodeStatus",
    STACK.instruction: "std_msgs/msg/String",
    STACK.diagnostics: "diagnostic_msgs/msg/DiagnosticArray",
}
CAMERA_TOPICS = {camera_topic(c, s): ("sensor_msgs/msg/Image" if s in ("rgb", "depth") else "sensor_msgs/msg/CameraInfo")
                 for c in CAMERA_NAMES for s in ("rgb", "depth", "rgb_info", "depth_info")}
KNOWN_TYPES = {**STACK_TOPICS, **CAMERA_TOPICS}
