"""Action chunks to joint targets: validation, the action space's meaning, and IK for every step.

A chunk is accepted whole or not at all: one bad step (unknown space, wrong shape, NaN, too old or
from the future, an unreachable pose, a pose outside the workspace, a joint jump the arm cannot
make in one control period) rejects it, with the reason, and nothing of it is executed.

"Unreachable" allows a small residual (`ReachTolerance`): a row IK cannot meet exactly, because it asks a
millimetre past a joint limit, is followed at the nearest pose the joints reach when that is close enough.

With `tool_orientation="top_down"` every row's orientation is first replaced by the nearest top-down one (its
heading kept): for a cell whose tasks all take objects from above, where a policy's tilt is noise that adds up
step by step (ee_delta rows are relative) until the wrist meets joint5's limit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ssm_vla.action_space import ActionSpace, get_action_space, tcp_poses, validate_actions
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics, nearest_top_down

from ssm_vla_ros.chunk_messages import Chunk

FLOAT32_SLACK_M = 1e-6
# Every row is planned (IK) under the executor's lock, where the control loop waits: ~0.5 ms a row, so a
# million-row chunk stalled the arm for minutes. The stack's policies send 10 rows; 100 are 10 s at 10 Hz.
MAX_HORIZON = 100
# Ruckig fails inside the control cycle (ValueError, not a refusal) on a row days apart; the stack's rows
# are 0.1 s apart, and a row a few seconds apart is no control period anyone means.
MAX_CONTROL_PERIOD_S = 5.0
TOOL_ORIENTATIONS = ("free", "top_down")  # what plan_chunk does with a row's tool orientation


class ChunkRejected(ValueError):
    """A chunk that must not be executed, with the reason for the log and diagnostics."""


@dataclass(frozen=True)
class ReachTolerance:
    """How close IK's best joints must bring the tool to a row's pose for the row to be followed there.

    0 and 0: only IK's own success (0.5 mm, 0.29 deg) counts. The joints are always within their limits (IK clamps
    them), and the workspace and step checks judge the pose they do reach, not the one asked for.
    """

    position_m: float = 0.0
    rotation_rad: float = 0.0

    @property
    def good_enough(self) -> tuple[float, float] | None:
        """For PiperKinematics.inverse: a warm-started near miss this close needs no restarts."""
        return (self.position_m, self.rotation_rad) if self.position_m > 0 or self.rotation_rad > 0 else None

    def accepts(self, result) -> bool:
        return result.success or (result.position_error <= self.position_m
                                  and result.rotation_error <= self.rotation_rad)


EXACT_REACH = ReachTolerance()  # IK's own success only


@dataclass(frozen=True)
class PlannedChunk:
    stamp_s: float
    period_s: float
    targets: np.ndarray  # (horizon, 7): joint1..joint6 rad, gripper opening m
    tcp: np.ndarray  # (horizon, 3) TCP positions the targets reach (for visualisation)
    near_rows: int = 0  # rows IK could not meet exactly, followed at the nearest reachable pose (ReachTolerance)


def check_timing(chunk: Chunk, now_s: float, max_age_s: float, max_future_s: float) -> None:
    age = now_s - chunk.stamp_s
    if age > max_age_s:
        raise ChunkRejected(f"chunk is {age:.3f} s old (limit {max_age_s} s)")
    if age < -max_future_s:
        raise ChunkRejected(f"chunk is stamped {-age:.3f} s in the future")
    if not (np.isfinite(chunk.period_s) and chunk.period_s > 0):
        raise ChunkRejected(f"control period {chunk.period_s} s is not positive")
    if chunk.period_s > MAX_CONTROL_PERIOD_S:
        raise ChunkRejected(f"control period {chunk.period_s:g} s is longer than {MAX_CONTROL_PERIOD_S:g} s")


def unpack(chunk: Chunk) -> tuple[ActionSpace, np.ndarray]:
    try:
        space = get_action_space(chunk.action_space)
    except KeyError as exc:
        raise ChunkRejected(exc.args[0]) from None
    if chunk.action_dim != space.dim:
        raise ChunkRejected(f"{space.name} has {space.dim} dims, the chunk says {chunk.action_dim}")
    if chunk.horizon > MAX_HORIZON:
        raise ChunkRejected(f"horizon {chunk.horizon} is more than the {MAX_HORIZON} rows the executor plans")
    flat = np.asarray(chunk.actions, dtype=float)
    if chunk.horizon < 1 or flat.size != chunk.horizon * chunk.action_dim:
        raise ChunkRejected(f"{flat.size} values for horizon {chunk.horizon} x dim {chunk.action_dim}")
    try:
        return space, validate_actions(space, flat.reshape(chunk.horizon, chunk.action_dim))
    except ValueError as exc:
        raise ChunkRejected(str(exc)) from None


def plan_chunk(
    chunk: Chunk,
    arm_q_at_stamp: np.ndarray,
    kinematics: PiperKinematics,
    max_speed: np.ndarray,
    gripper_max: float,
    workspace_problem: Callable[[np.ndarray], str | None],
    reach: ReachTolerance = EXACT_REACH,
    tool_orientation: str = "free",
) -> PlannedChunk:
    """Joint targets for every step of a (timing-checked) chunk, or ChunkRejected."""
    if tool_orientation not in TOOL_ORIENTATIONS:
        raise ValueError(f"tool_orientation must be one of {', '.join(TOOL_ORIENTATIONS)}, got {tool_orientation!r}")
    space, actions = unpack(chunk)
    near_rows = 0
    if space.kind == "joint_absolute":
        targets = actions.copy()
    else:
        poses = tcp_poses(space, actions, kinematics.forward(arm_q_at_stamp))
        if tool_orientation == "top_down":
            for pose in poses:
                pose[:3, :3] = nearest_top_down(pose[:3, :3])
        # The cheap refusal first: IK spends all its iterations on a pose it cannot reach (a bad policy's 1000 m
        # took ~100 ms per row), and it runs under the executor's lock, where the control loop waits for it.
        for i, pose in enumerate(poses):
            problem = workspace_problem(pose[:3, 3])
            if problem:
                raise ChunkRejected(f"step {i}: {problem}")
        targets = np.empty((len(poses), 7))
        q = np.asarray(arm_q_at_stamp, dtype=float)
        for i, pose in enumerate(poses):
            result = kinematics.inverse(pose, q, rest=HOME_ARM_POSITIONS, good_enough=reach.good_enough)
            if not reach.accepts(result):
                raise ChunkRejected(f"step {i}: no IK solution for the TCP at {np.round(pose[:3, 3], 3).tolist()} "
                                    f"(residual {result.position_error * 1000:.1f} mm, "
                                    f"{np.degrees(result.rotation_error):.1f} deg; followed up to "
                                    f"{reach.position_m * 1000:.1f} mm, {np.degrees(reach.rotation_rad):.1f} deg)")
            near_rows += not result.success
            q = result.q
            targets[i, :6] = q
        targets[:, 6] = actions[:, 6]
    # Chunks carry float32: 0.07 arrives as 0.0700000003. Within that rounding a value is the limit.
    bad_gripper = np.flatnonzero((targets[:, 6] < -FLOAT32_SLACK_M) | (targets[:, 6] > gripper_max + FLOAT32_SLACK_M))
    if bad_gripper.size:
        raise ChunkRejected(f"step {int(bad_gripper[0])}: gripper opening {targets[bad_gripper[0], 6]:.4f} m "
                            f"outside [0, {gripper_max}]")
    targets[:, 6] = np.clip(targets[:, 6], 0.0, gripper_max)
    tcp = np.array([kinematics.forward(t[:6])[:3, 3] for t in targets])
    for i, position in enumerate(tcp):
        problem = workspace_problem(position)
        if problem:
            raise ChunkRejected(f"step {i}: {problem}")
    # A step the arm cannot make in one period even at full speed: a branch flip, or a bad policy.
    steps = np.abs(np.diff(np.vstack([np.asarray(arm_q_at_stamp)[None, :6], targets[:, :6]]), axis=0))
    too_fast = steps > 1.5 * max_speed[None, :6] * chunk.period_s + 1e-9
    if too_fast.any():
        i, j = (int(v) for v in np.argwhere(too_fast)[0])
        raise ChunkRejected(f"step {i}: joint{j + 1} would move {steps[i, j]:.3f} rad in {chunk.period_s} s")
    return PlannedChunk(chunk.stamp_s, chunk.period_s, targets, tcp, near_rows)
