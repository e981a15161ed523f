"""One recorded episode as arrays on the control period: frames, proprio, executed actions, language.

Source: a bag written by the recorder, opened with ssm_vla.data.bags.open_episode. The parts used:
- `observation` (ssm_vla_msgs/Observation): the synchronised camera set and joint state the policy
  saw. The episode's steps are the observations resampled onto a grid of `control_period_s`
  (nearest observation within half a period; a longer gap is an error naming the time).
- `joint_ctrl_single` (sensor_msgs/JointState): what was commanded, for the gripper column (see below).
- `episode_status` (ssm_vla_msgs/EpisodeStatus): the episode's id, subtasks and instructions. A bag
  holds one episode; messages before its first status (the recorder starts just before the reset)
  are dropped.

Executed actions, in the named action space: action k takes step k to step k+1. The arm part is
what the arm actually did: the TCP pose (forward kinematics of the measured joints) at step k+1,
expressed in the space (ee_delta: relative to the measured pose at step k). The gripper column is
the opening *commanded* at step k+1: a gripper closed on an object measures the object's width, yet
the action that holds it is "close". The last step's action holds still.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ssm_vla.action_space import actions_from_poses, get_action_space
from ssm_vla.data.bags import BagError
from ssm_vla.data.episode_metadata import EpisodeMetadata
from ssm_vla.images import decode_color, decode_depth, image_problem
from ssm_vla.interface import (
    ARM_JOINT_NAMES,
    CAMERA_ENCODINGS,
    DRIVER,
    GRIPPER_JOINT_NAME,
    STACK,
    JointStateError,
    joint_positions,
)
from ssm_vla.robot.kinematics import PiperKinematics

REQUIRED_TOPICS = (STACK.observation, DRIVER.joint_command, STACK.episode_status)  # as the stack names them


def resolve_topic(bag_topics, name: str, source: str) -> str:
    """The bag's name for one of the stack's (relative) topics: "/observation", or "/robot1/observation"
    when the graph ran in a namespace. BagError when it is missing or ambiguous."""
    if name in bag_topics:
        return name
    matches = [t for t in bag_topics if t == "/" + name or t.endswith("/" + name)]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        raise BagError(source, f"missing: not recorded (the bag has {', '.join(sorted(bag_topics)) or 'no topics'})",
                       name)
    raise BagError(source, f"ambiguous: recorded as {', '.join(sorted(matches))}", name)
DEPTH_SCALE_MM = 1000.0  # depth is stored as uint16 millimetres (0 = no return), as 16UC1 drivers do


@dataclass
class EpisodeArrays:
    """Arrays of one episode, T steps one control period apart (index 0 = the first observation)."""

    source: str  # the bag directory
    metadata: EpisodeMetadata
    control_period_s: float
    action_space: str
    time_s: np.ndarray  # (T,) sim/wall seconds of each step's observation
    rgb: dict[str, np.ndarray]  # camera -> (T, H, W, 3) uint8
    depth_mm: dict[str, np.ndarray]  # camera -> (T, H, W) uint16 millimetres
    proprio: np.ndarray  # (T, 7) joint1..joint6 rad, gripper opening m (measured)
    actions: np.ndarray  # (T, action_dim) executed actions (see the module docstring)
    instruction: list[str]  # (T,) instruction in force at each step
    subtask: np.ndarray  # (T,) int: index of the subtask being attempted
    camera_info: dict[str, dict] = field(default_factory=dict)  # camera -> {"k": 9 floats, "width", "height"}

    @property
    def length(self) -> int:
        return len(self.time_s)


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _problem(source: str, topic: str, message: str) -> BagError:
    return BagError(source, message, topic)


def _check_image(image, stream: str, source: str, topic: str) -> None:
    """BagError unless the image is in the Observation's encoding for `stream` (CameraFrame.msg) and
    its data fits its size; the decoders then accept it."""
    problem = image_problem(image, (CAMERA_ENCODINGS[stream],))
    if problem:
        raise _problem(source, topic, problem)


def decode_rgb(image, source: str, topic: str) -> np.ndarray:
    """An Observation's colour image (rgb8) as (H, W, 3) uint8."""
    _check_image(image, "rgb", source, topic)
    return decode_color(image, topic)


def decode_depth_mm(image, source: str, topic: str) -> np.ndarray:
    """An Observation's depth image (32FC1 metres) as (H, W) uint16 millimetres, 0 = no return."""
    _check_image(image, "depth", source, topic)
    metres = decode_depth(image, topic)  # invalid pixels (NaN, inf, <= 0) are already 0
    return np.clip(np.rint(metres * DEPTH_SCALE_MM), 0, np.iinfo(np.uint16).max).astype(np.uint16)


def extract_episode(episode, control_period_s: float, action_space: str,
                    kinematics: PiperKinematics | None = None) -> EpisodeArrays:
    """The arrays of one opened bag (bag_reader.open_episode), or BagError naming file, topic, problem."""
    source = str(episode.path)
    space = get_action_space(action_space)
    observation_topic, command_topic, status_topic = (resolve_topic(episode.topics, t, source)
                                                       for t in REQUIRED_TOPICS)
    for topic in (observation_topic, command_topic, status_topic):
        if episode.topics[topic].count == 0:
            raise BagError(source, "has no messages: the dataset needs it", topic)
    observations: list = []
    commands: list[tuple[float, float]] = []  # (time, commanded gripper opening)
    statuses: list = []
    last_stamp: dict[str, float] = {}
    for topic, _, msg in episode.messages([observation_topic, command_topic, status_topic]):
        stamp = _stamp_s(msg.header)
        if stamp < last_stamp.get(topic, -np.inf):
            raise _problem(source, topic, f"stamps go backwards ({stamp:.6f} s after {last_stamp[topic]:.6f} s)")
        last_stamp[topic] = stamp
        if topic == observation_topic:
            observations.append(msg)
        elif topic == command_topic:
            if GRIPPER_JOINT_NAME in msg.name:
                at = list(msg.name).index(GRIPPER_JOINT_NAME)
                # A corrupt command would put NaN (or nothing) into the gripper column of every action after it.
                if at >= len(msg.position) or not np.isfinite(msg.position[at]):
                    raise _problem(source, topic, f"command at {stamp:.3f} s has no finite {GRIPPER_JOINT_NAME} "
                                                  f"position ({len(msg.position)} positions for {len(msg.name)} names)")
                commands.append((stamp, float(msg.position[at])))
        else:
            statuses.append((stamp, msg))
    episode_id = statuses[-1][1].episode_id
    start = next(stamp for stamp, s in statuses if s.episode_id == episode_id)
    statuses = [(t, s) for t, s in statuses if s.episode_id == episode_id]
    observations = [o for o in observations if _stamp_s(o.header) >= start - 1e-9]
    if len(observations) < 2:
        raise _problem(source, observation_topic, f"{len(observations)} observation(s) in episode {episode_id}: "
                                                  "too short to make a step")
    if not commands:
        raise _problem(source, command_topic, "no command carries the gripper")

    obs_times = np.array([_stamp_s(o.header) for o in observations])
    grid = np.arange(obs_times[0], obs_times[-1] + 1e-9, control_period_s)
    nearest = np.clip(np.searchsorted(obs_times, grid), 1, len(obs_times) - 1)
    nearest = np.where(np.abs(obs_times[nearest - 1] - grid) <= np.abs(obs_times[nearest] - grid), nearest - 1, nearest)
    gaps = np.abs(obs_times[nearest] - grid) > control_period_s / 2 + 1e-6
    if gaps.any():
        at = grid[int(np.argmax(gaps))]
        raise _problem(source, observation_topic, f"no observation within {control_period_s / 2:.3f} s of "
                                                  f"t={at:.3f} s: a gap in the recording")
    steps = [observations[i] for i in nearest]

    rgb: dict[str, list] = {}
    depth: dict[str, list] = {}
    infos: dict[str, dict] = {}
    proprio = np.empty((len(steps), 7))
    instructions = []
    for k, obs in enumerate(steps):
        names = [c.name for c in obs.cameras]
        if k and names != list(rgb):
            raise _problem(source, observation_topic, f"camera set changed at t={grid[k]:.3f} s: {names}")
        for frame in obs.cameras:
            colour = decode_rgb(frame.rgb, source, f"{observation_topic} ({frame.name} rgb)")
            metric = decode_depth_mm(frame.depth, source, f"{observation_topic} ({frame.name} depth)")
            if colour.shape[:2] != metric.shape:
                raise _problem(source, observation_topic, f"{frame.name}: rgb {colour.shape[1]}x{colour.shape[0]} "
                                                          f"and depth {metric.shape[1]}x{metric.shape[0]} differ")
            if rgb.get(frame.name) and rgb[frame.name][0].shape != colour.shape:
                raise _problem(source, observation_topic, f"{frame.name}: image size changed at t={grid[k]:.3f} s "
                                                          f"from {rgb[frame.name][0].shape} to {colour.shape}")
            rgb.setdefault(frame.name, []).append(colour)
            depth.setdefault(frame.name, []).append(metric)
            infos.setdefault(frame.name, {"k": [float(v) for v in frame.info.k], "width": int(frame.info.width),
                                          "height": int(frame.info.height)})
        try:
            proprio[k] = joint_positions(obs.joint_state)
        except JointStateError as exc:
            raise _problem(source, observation_topic, str(exc)) from None
        instructions.append(obs.instruction)
    status_times = np.array([t for t, _ in statuses])
    status_at = np.clip(np.searchsorted(status_times, grid, side="right") - 1, 0, len(statuses) - 1)
    subtask = np.array([statuses[i][1].current_subtask for i in status_at], dtype=np.int64)
    # An observation taken before the instruction reached camera ingest carries none: use the episode's.
    instructions = [text or statuses[i][1].instruction for text, i in zip(instructions, status_at)]

    kin = kinematics or PiperKinematics()
    arm = proprio[:, : len(ARM_JOINT_NAMES)]
    poses = np.array([kin.forward(q) for q in arm])
    command_times = np.array([t for t, _ in commands])
    command_values = np.array([v for _, v in commands])
    next_index = np.minimum(np.arange(len(steps)) + 1, len(steps) - 1)
    at_next = np.clip(np.searchsorted(command_times, grid[next_index], side="right") - 1, 0, len(commands) - 1)
    openings = command_values[at_next]
    openings[-1] = openings[-2] if len(openings) > 1 else openings[-1]
    if space.kind == "joint_absolute":
        actions = np.column_stack([arm[next_index], openings])
    elif space.kind == "ee_delta":
        actions = np.stack([actions_from_poses(space, poses[j:j + 1], openings[k:k + 1], start_pose=poses[k])[0]
                            for k, j in enumerate(next_index)])
    else:
        actions = actions_from_poses(space, poses[next_index], openings)
    return EpisodeArrays(
        source=source, metadata=episode.metadata, control_period_s=control_period_s, action_space=space.name,
        time_s=grid - grid[0] + (obs_times[0] - start), rgb={c: np.stack(v) for c, v in rgb.items()},
        depth_mm={c: np.stack(v) for c, v in depth.items()}, proprio=proprio, actions=actions,
        instruction=instructions, subtask=subtask, camera_info=infos,
    )


def episode_name(path: str | Path) -> str:
    return Path(path).name
