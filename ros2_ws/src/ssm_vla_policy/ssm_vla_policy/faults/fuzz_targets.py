"""The nodes' validation paths as fuzz targets: each takes a message as the node's callback gets it, runs the
code that callback runs on it, and checks what comes out. No rclpy: the message classes import without it.

    executor.action_chunk     chunk_from_message + ExecutorCore.on_chunk, then a control cycle
    executor.joint_state      joint_positions + ExecutorCore.on_joint_state (stamp as the cycle's time), a cycle
    policy.observation        frame_from_observation (what the policy node feeds the model)
    camera_ingest.rgb/.depth  CameraProcessor.process (decode, crop/resize) of a camera's images
    camera_ingest.joint_state joint_positions (the state the Observation carries)
    sim_bridge.joint_command  parse_joint_command (the driver's command parsing)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Duration, Time
from sensor_msgs.msg import Image, JointState
from ssm_vla.interface import DRIVER_JOINT_NAMES, JointStateError, joint_positions
from ssm_vla.robot.description import HOME_ARM_POSITIONS, load_description
from ssm_vla_msgs.msg import ActionChunk, CameraFrame, Observation

from ssm_vla_policy.faults.fuzz_messages import Case, Corruption, Target

STAMP_S = 100.0
CAMERA = 64  # the policy target's camera size (height = width)
HOME = np.array([*HOME_ARM_POSITIONS, 0.03])
_DESCRIPTION = load_description()
_STAMP_WORDS = ("stamp", "old", "future", "before the executor", "time")


def _time(seconds: float) -> Time:
    return Time(sec=int(seconds), nanosec=round((seconds % 1) * 1e9))


def _bad_joints(q: np.ndarray) -> str | None:
    """Why a joint1..6 + gripper vector is not something to send to the arm (None: it is)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (7,) or not np.all(np.isfinite(q)):
        return f"not 7 finite values: {q.tolist()}"
    for i, limits in enumerate(_DESCRIPTION.arm):
        if not limits.contains(q[i], -1e-6):
            return f"joint{i + 1} {q[i]:.4f} outside [{limits.lower}, {limits.upper}]"
    if not -1e-6 <= q[6] <= _DESCRIPTION.gripper_max_opening + 1e-6:
        return f"gripper {q[6]:.4f} outside [0, {_DESCRIPTION.gripper_max_opening}]"
    return None


def valid_joint_state(stamp_s: float = STAMP_S, positions=HOME) -> JointState:
    msg = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in positions],
                     velocity=[0.0] * 7, effort=[0.0] * 7)
    msg.header.stamp = _time(stamp_s)
    return msg


# ----------------------------------------------------------------------------------------------- executor

class _Executor:
    """An ExecutorCore that has heard the arm at home for 0.1 s, as the node has before any chunk."""

    def __init__(self) -> None:
        from ssm_vla_policy.execution.executor_core import ExecutorCore

        self.core = ExecutorCore()
        self.core.on_driver_target(HOME)  # what the driver holds: the core starts at once
        for i in range(20):
            t = STAMP_S - 0.1 + i * 0.005
            self.core.on_joint_state(t, HOME, t)
            self.core.cycle(t)

    def commands_after(self, now_s: float, cycles: int = 5) -> str | None:
        """Run cycles on good states from now_s on; why a command is bad, or None."""
        for i in range(cycles):
            t = now_s + (i + 1) * 0.005
            self.core.on_joint_state(t, HOME, t)
            result = self.core.cycle(t)
            if result.command is not None:
                problem = _bad_joints(result.command)
                if problem:
                    return f"bad output: command at t={t:.3f} s {problem}"
        return None


def valid_chunk() -> ActionChunk:
    rows = np.zeros((10, 7), dtype=np.float32)
    rows[:, 0] = 0.002  # 2 mm per step along x: a motion, inside the workspace
    rows[:, 6] = 0.03
    msg = ActionChunk(action_space="ee_delta@1", horizon=10, action_dim=7, control_period=Duration(sec=0,
                      nanosec=100_000_000), actions=rows.ravel().tolist())
    msg.header.stamp = _time(STAMP_S)
    msg.header.frame_id = "base_link"
    return msg


def _run_chunk(msg: ActionChunk) -> str | None:
    from ssm_vla_policy.execution.chunks import ChunkRejected
    from ssm_vla_ros.chunk_messages import chunk_from_message

    executor = _Executor()
    chunk = chunk_from_message(msg)
    reason = executor.core.on_chunk(STAMP_S + 0.005, chunk)
    if reason:
        raise ChunkRejected(reason)
    planned = executor.core.planned
    for i, target in enumerate(planned.targets):
        problem = _bad_joints(target)
        if problem:
            return f"bad output: planned step {i} {problem}"
    return executor.commands_after(STAMP_S + 0.005)


def _chunk_extra() -> list[Case]:
    """A chunk whose size fields agree with a huge array: the executor would plan (IK) every row."""
    def consistent_huge(m: ActionChunk) -> None:
        rows = 1_000_000
        m.horizon = rows
        m.actions = np.zeros(rows * 7, dtype=np.float32).tolist()

    def long_but_consistent(m: ActionChunk) -> None:
        rows = 5_000
        values = np.zeros((rows, 7), dtype=np.float32)
        values[:, 6] = 0.03
        m.horizon = rows
        m.actions = values.ravel().tolist()

    return [Case("executor.action_chunk", (Corruption("horizon+actions", "huge_consistent", consistent_huge),)),
            Case("executor.action_chunk", (Corruption("horizon+actions", "long_consistent", long_but_consistent),))]


def _run_joint_state(msg: JointState) -> str | None:
    from ssm_vla_policy.execution.state_input import state_times

    executor = _Executor()
    # As executor_node._on_state with cycle_trigger joint_state, its clock at STAMP_S.
    positions = joint_positions(msg, DRIVER_JOINT_NAMES)
    now, measured_at = state_times(msg.header.stamp.sec, msg.header.stamp.nanosec, STAMP_S, True)
    ignored = executor.core.on_joint_state(now, positions, measured_at)
    if ignored:
        raise JointStateError(ignored)
    result = executor.core.cycle(now)
    if result.command is not None and (problem := _bad_joints(result.command)):
        return f"bad output: command {problem}"
    # The node goes on: good states after it must still give good commands, and the state watchdog must
    # still notice when they stop.
    problem = executor.commands_after(STAMP_S + 0.005)
    if problem:
        return problem
    if not executor.core.safety.state_watchdog.expired(STAMP_S + 0.005 * 5 + 1.0):
        return "bad output: the state watchdog no longer expires 1 s after the last good state"
    return None


# ------------------------------------------------------------------------------------------------ images

def _image(encoding: str, h: int, w: int, fill: int = 50) -> Image:
    bpp = {"rgb8": 3, "bgr8": 3, "32FC1": 4, "16UC1": 2}[encoding]
    if encoding == "32FC1":
        data = np.full((h, w), 0.5, dtype="<f4").tobytes()
    elif encoding == "16UC1":
        data = np.full((h, w), 500, dtype="<u2").tobytes()
    else:
        data = (np.arange(h * w * 3, dtype=np.uint32) % 251 + fill).astype(np.uint8).tobytes()
    msg = Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=bpp * w, data=data)
    msg.header.stamp = _time(STAMP_S)
    msg.header.frame_id = "scene_camera_optical_frame"
    return msg


def valid_observation() -> Observation:
    msg = Observation(instruction="lift the blue block", sync_skew_s=0.001)
    msg.header.stamp, msg.header.frame_id = _time(STAMP_S), "base_link"
    for i, name in enumerate(("scene", "wrist")):
        frame = CameraFrame(name=name, rgb=_image("rgb8", CAMERA, CAMERA, 10 * i), depth=_image("32FC1", CAMERA, CAMERA))
        frame.info.width = frame.info.height = CAMERA
        frame.info.header = frame.rgb.header
        msg.cameras.append(frame)
    msg.joint_state = valid_joint_state()
    msg.ee_pose.header = msg.header
    msg.ee_pose.pose.orientation.w = 1.0
    return msg


def _run_observation(msg: Observation) -> str | None:
    from ssm_vla_policy.inference.observations import frame_from_observation

    frame = frame_from_observation(msg, ("scene", "wrist"), {"scene": (CAMERA, CAMERA), "wrist": (CAMERA, CAMERA)})
    for camera, rgb in frame.rgb.items():
        if rgb.shape != (CAMERA, CAMERA, 3) or rgb.dtype != np.uint8:
            return f"bad output: camera {camera} image {rgb.shape} {rgb.dtype}"
    if frame.proprio.shape != (7,) or not np.all(np.isfinite(frame.proprio)):
        return f"bad output: proprio {frame.proprio.tolist()}"
    return None


def _processed_problem(out, size: tuple[int, int]) -> str | None:
    w, h = size
    if out.rgb.shape != (h, w, 3) or out.rgb.dtype != np.uint8:
        return f"bad output: rgb {out.rgb.shape} {out.rgb.dtype}"
    if out.depth.shape != (h, w) or not np.all(np.isfinite(out.depth)) or (out.depth < 0).any():
        return f"bad output: depth {out.depth.shape} with non-finite or negative metres"
    if not (np.all(np.isfinite(out.k)) and np.all(np.isfinite(out.p))):
        return "bad output: non-finite intrinsics"
    return None


def _ingest(corrupt: str) -> Callable[[Image], str | None]:
    """camera_ingest's processing of one camera with the rgb (or the depth) image corrupted; output 32x32."""
    def run(msg: Image) -> str | None:
        from ssm_vla_policy.observation.assemble import CameraProcessor

        processor = CameraProcessor("scene", (32, 32), "cameras/scene/color/image_raw",
                                    "cameras/scene/aligned_depth_to_color/image_raw")
        rgb, depth = (msg, _image("16UC1", 48, 64)) if corrupt == "rgb" else (_image("rgb8", 48, 64), msg)
        k = [40.0, 0.0, 32.0, 0.0, 40.0, 24.0, 0.0, 0.0, 1.0]
        p = [40.0, 0.0, 32.0, 0.0, 0.0, 40.0, 24.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        return _processed_problem(processor.process(rgb, depth, k, p), (32, 32))

    return run


def _run_ingest_state(msg: JointState) -> str | None:
    positions = joint_positions(msg)
    if positions.shape != (7,) or not np.all(np.isfinite(positions)):
        return f"bad output: positions {positions.tolist()}"
    return None


# -------------------------------------------------------------------------------------------- sim bridge

def valid_command() -> JointState:
    msg = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in HOME],
                     velocity=[0.0] * 6 + [50.0], effort=[0.0] * 6 + [1.0])
    msg.header.stamp = _time(STAMP_S)
    return msg


def _run_command(msg: JointState) -> str | None:
    from ssm_vla_ros.driver_commands import JointTarget, parse_joint_command

    previous = JointTarget(np.asarray(HOME_ARM_POSITIONS, dtype=float), 0.03, 1.0, 2.0)
    target = parse_joint_command(msg.name, msg.position, msg.velocity, msg.effort, _DESCRIPTION, previous)
    problem = _bad_joints(np.r_[target.arm, target.gripper])
    if problem:
        return f"bad output: target {problem}"
    if not (0 < target.speed_fraction <= 1 and np.isfinite(target.gripper_force) and target.gripper_force > 0):
        return f"bad output: speed {target.speed_fraction}, force {target.gripper_force}"
    return None


def targets() -> list[Target]:
    from ssm_vla_policy.execution.chunks import ChunkRejected
    from ssm_vla_policy.inference.observations import ObservationError
    from ssm_vla_ros.driver_commands import CommandRejected

    import ssm_vla.vla.policy  # noqa: F401 -- torch, imported once here: not inside the first case's time budget

    state_aliases = {"name": ("joint state", "joint"), "position": ("position", "joint state")}
    return [
        Target("executor.action_chunk", "ssm_vla_msgs/ActionChunk", valid_chunk, _run_chunk, (ChunkRejected,),
               {"header.stamp": _STAMP_WORDS, "actions": ("actions", "values", "step", "row", "gripper", "NaN"),
                "action_space": ("space", "dims", "step"), "horizon+actions": ("horizon", "rows"),
                "control_period": ("period",), "action_dim": ("dim",)},
               _chunk_extra),
        Target("executor.joint_state", "sensor_msgs/JointState", valid_joint_state, _run_joint_state,
               (JointStateError,), state_aliases),
        Target("policy.observation", "ssm_vla_msgs/Observation", valid_observation, _run_observation,
               (ObservationError,), {"cameras": ("camera", "image"), "joint_state": ("joint state",)}),
        Target("camera_ingest.rgb", "sensor_msgs/Image", lambda: _image("rgb8", 48, 64), _ingest("rgb"),
               (ValueError,), {"": ("image", "encoding", "rgb")}),
        Target("camera_ingest.depth", "sensor_msgs/Image", lambda: _image("16UC1", 48, 64), _ingest("depth"),
               (ValueError,), {"": ("depth", "encoding")}),
        Target("camera_ingest.joint_state", "sensor_msgs/JointState", valid_joint_state, _run_ingest_state,
               (JointStateError,), state_aliases),
        Target("sim_bridge.joint_command", "sensor_msgs/JointState", valid_command, _run_command, (CommandRejected,),
               {"name": ("joint", "names"), "position": ("position", "target", "gripper", "joint"),
                "velocity": ("velocity", "speed"), "effort": ("effort",)}),
    ]
