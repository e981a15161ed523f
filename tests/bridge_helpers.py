"""Starting the sim bridge in a test and watching what it publishes."""

from __future__ import annotations

from pathlib import Path

from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool

from ros_helpers import spin_until
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla_msgs.msg import EpisodeStatus
from ssm_vla_msgs.srv import ResetEpisode
from ssm_vla_policy.ament import find_executable

BRIDGE = find_executable("piper_sim_bridge", "sim_bridge")


def stamp_of(message) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def start_bridge(processes, name: str, log: Path | None = None, **parameters):
    """`parameters` are the bridge's ROS parameters; `log` (a path) takes its output instead of a pipe."""
    args = [BRIDGE, "--ros-args", "-r", f"__node:={name}"]
    for key, value in parameters.items():
        args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    return processes.start(args, log=log)


class Watch:
    """Keeps what the bridge publishes."""

    def __init__(self, node):
        self.node = node
        self.states: list[JointState] = []
        self.clocks: list[float] = []
        self.images: dict[str, list[Image]] = {}
        self.infos: list[CameraInfo] = []
        self.episodes: list[EpisodeStatus] = []
        node.create_subscription(JointState, "joint_states_single", self.states.append, 50)
        node.create_subscription(Clock, "/clock", lambda m: self.clocks.append(m.clock.sec + m.clock.nanosec * 1e-9), 50)
        node.create_subscription(EpisodeStatus, "episode_status", self.episodes.append, 10)
        node.create_subscription(CameraInfo, "cameras/scene/color/camera_info", self.infos.append, qos_profile_sensor_data)
        for topic in ("cameras/scene/color/image_raw", "cameras/scene/depth/image_raw",
                      "cameras/wrist/color/image_raw", "cameras/wrist/depth/image_raw"):
            self.images[topic] = []
            node.create_subscription(Image, topic, self.images[topic].append, qos_profile_sensor_data)
        self.command_pub = node.create_publisher(JointState, "joint_ctrl_single", 10)
        self.enable_pub = node.create_publisher(Bool, "enable_flag", 10)
        self.reset_client = node.create_client(ResetEpisode, "reset_episode")

    def spin(self, seconds: float) -> None:
        spin_until(self.node, lambda: False, seconds)

    def position(self) -> list[float]:
        return list(self.states[-1].position)

    def command(self, positions, names=DRIVER_JOINT_NAMES) -> None:
        self.command_pub.publish(JointState(name=list(names), position=[float(p) for p in positions]))

    def enable(self, on: bool = True) -> None:
        self.enable_pub.publish(Bool(data=on))
        self.spin(0.3)

    def enable_at_home(self) -> None:
        """Enabled, and a fresh episode: the arm back at home from wherever it sagged while limp (disabled)."""
        self.enable()
        assert self.reset(["put_ball_in_box"], 0, "A").success
        self.spin(0.5)

    def reset(self, tasks, seed, variant) -> ResetEpisode.Response:
        assert spin_until(self.node, self.reset_client.service_is_ready, 20)
        future = self.reset_client.call_async(ResetEpisode.Request(tasks=list(tasks), seed=seed, variant=variant))
        assert spin_until(self.node, future.done, 20)
        return future.result()
