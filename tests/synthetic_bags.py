"""Episode bags written without ROS, with a known motion, for the dataset tests (and bad ones on purpose)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ssm_vla.data.bags import EpisodeBagWriter, load_typestore
from ssm_vla.data.episode_metadata import EpisodeMetadata
from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK
from ssm_vla.robot.description import HOME_ARM_POSITIONS

REPO = Path(__file__).resolve().parents[1]
MSG_DIR = REPO / "ros2_ws" / "src" / "ssm_vla_msgs" / "msg"
STORE = load_typestore([MSG_DIR])
T = STORE.types


@dataclass
class Faults:
    rgb_encoding: str = "rgb8"
    backwards_at: int | None = None  # observation index whose stamp jumps back
    size_change_at: int | None = None
    skip_topics: tuple[str, ...] = ()
    skip_observations: tuple[int, ...] = ()


@dataclass
class Recipe:
    steps: int = 30  # observations, one per period
    period_s: float = 0.1
    size: tuple[int, int] = (16, 24)  # H, W
    cameras: tuple[str, ...] = ("scene", "wrist")
    task: str = "lift_blue_block"
    instruction: str = "lift the blue block"
    success: bool = True
    seed: int = 0
    start_s: float = 100.0
    faults: Faults = field(default_factory=Faults)


def arm_at(t: float) -> np.ndarray:
    """The known arm motion: every joint swings slowly about the home posture."""
    return np.asarray(HOME_ARM_POSITIONS) + 0.1 * np.sin(0.5 * t + np.arange(6))


def gripper_command_at(t: float) -> float:
    return 0.07 if t < 1.5 else 0.0


def gripper_measured_at(t: float) -> float:
    return 0.07 if t < 1.5 else 0.02  # closed on a 4 cm object... measured 2 cm per finger pair


def _time(s: float):
    ns = round(s * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(s: float, frame: str = ""):
    return T["std_msgs/msg/Header"](stamp=_time(s), frame_id=frame)


def _joint_state(s: float, arm, gripper):
    return T["sensor_msgs/msg/JointState"](header=_header(s), name=list(DRIVER_JOINT_NAMES),
                                           position=np.r_[arm, gripper].astype(np.float64),
                                           velocity=np.zeros(0), effort=np.zeros(0))


def _image(s: float, frame: str, h: int, w: int, encoding: str, pixels: np.ndarray):
    data = np.ascontiguousarray(pixels).view(np.uint8).ravel()
    return T["sensor_msgs/msg/Image"](header=_header(s, frame), height=h, width=w, encoding=encoding,
                                      is_bigendian=0, step=data.size // h, data=data)


def _info(s: float, frame: str, h: int, w: int):
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    k = np.array([20.0, 0, w / 2, 0, 20.0, h / 2, 0, 0, 1])
    return T["sensor_msgs/msg/CameraInfo"](header=_header(s, frame), height=h, width=w, distortion_model="plumb_bob",
                                           d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=np.zeros(12), binning_x=0,
                                           binning_y=0, roi=roi)


def frame_pixels(step: int, camera_index: int, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour and depth (metres) that encode the step, so tests can tell frames apart."""
    rgb = np.full((h, w, 3), (step * 7 + camera_index * 50) % 256, dtype=np.uint8)
    rgb[..., 1] = camera_index
    depth = np.full((h, w), 0.5 + 0.01 * step, dtype=np.float32)
    depth[0, 0] = np.nan  # a pixel without a return
    return rgb, depth


def write_episode(path: Path, recipe: Recipe | None = None) -> Path:
    r = recipe or Recipe()
    f = r.faults
    meta = EpisodeMetadata(tasks=[r.task], instructions=[r.instruction], source="scripted_expert", seed=r.seed,
                           variant="A", action_space="ee_delta@1", control_period_s=r.period_s)
    writer = EpisodeBagWriter(path, meta, STORE)
    # Resolved names, as the recorder writes them (the graph runs in the root namespace).
    topics = {STACK.observation: "ssm_vla_msgs/msg/Observation", DRIVER.joint_command: "sensor_msgs/msg/JointState",
              DRIVER.joint_states: "sensor_msgs/msg/JointState", STACK.episode_status: "ssm_vla_msgs/msg/EpisodeStatus"}
    topics = {k: v for k, v in topics.items() if k not in f.skip_topics}
    for topic, msgtype in topics.items():
        writer.add_topic("/" + topic, msgtype)

    def put(topic: str, s: float, msg, msgtype: str):
        if topic in topics:
            writer.write("/" + topic, round(s * 1e9), STORE.serialize_cdr(msg, msgtype))

    status = T["ssm_vla_msgs/msg/EpisodeStatus"]
    put(STACK.episode_status, r.start_s - 0.5, status(header=_header(r.start_s - 0.5), episode_id=6, seed=0, variant="A",
                                                    tasks=["open_drawer"], subtask_done=np.array([True]), current_subtask=1,
                                                    instruction="", success=True, elapsed_s=9.0),
        "ssm_vla_msgs/msg/EpisodeStatus")
    end_s = r.start_s + r.steps * r.period_s
    for tick in range(round((end_s - r.start_s) * 200)):
        s = r.start_s + tick / 200
        t = s - r.start_s
        put(DRIVER.joint_states, s, _joint_state(s, arm_at(t), gripper_measured_at(t)), "sensor_msgs/msg/JointState")
        put(DRIVER.joint_command, s, _joint_state(s, arm_at(t + 0.05), gripper_command_at(t)),
            "sensor_msgs/msg/JointState")
        if tick % 20 == 0:
            done = r.success and t > 2.0
            put(STACK.episode_status, s, status(header=_header(s), episode_id=7, seed=r.seed, variant="A",
                                                tasks=[r.task], subtask_done=np.array([done]), current_subtask=int(done),
                                                instruction="" if done else r.instruction, success=done, elapsed_s=t),
                "ssm_vla_msgs/msg/EpisodeStatus")
        step, rest = divmod(tick, round(r.period_s * 200))
        if rest or step in f.skip_observations:
            continue
        stamp = s - 1.0 if step == f.backwards_at else s
        h, w = r.size if f.size_change_at is None or step < f.size_change_at else (r.size[0] + 2, r.size[1])
        frames = []
        for c, camera in enumerate(r.cameras):
            rgb, depth = frame_pixels(step, c, h, w)
            optical = f"{camera}_camera_optical_frame"
            frames.append(T["ssm_vla_msgs/msg/CameraFrame"](
                name=camera, rgb=_image(stamp, optical, h, w, f.rgb_encoding, rgb),
                depth=_image(stamp, optical, h, w, "32FC1", depth), info=_info(stamp, optical, h, w)))
        pose = T["geometry_msgs/msg/PoseStamped"](header=_header(stamp, "base_link"), pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        obs = T["ssm_vla_msgs/msg/Observation"](
            header=_header(stamp, "base_link"), cameras=frames,
            joint_state=_joint_state(stamp, arm_at(t), gripper_measured_at(t)), ee_pose=pose,
            instruction=r.instruction if step else "", sync_skew_s=0.0)
        put(STACK.observation, s, obs, "ssm_vla_msgs/msg/Observation")
    writer.close(success=r.success)
    return path
