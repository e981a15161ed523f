"""Action chunks become joint targets whole, or are rejected whole with the reason (ROS-free)."""

from __future__ import annotations

import numpy as np
import pytest

from joint_limit_poses import delta_row_past_joint5_limit, on_joint5_limit
from ssm_vla.robot.description import HOME_ARM_POSITIONS, load_description
from ssm_vla.robot.kinematics import PiperKinematics, pose_matrix, top_down_rotation
from ssm_vla_policy.execution.chunks import (
    EXACT_REACH,
    Chunk,
    ChunkRejected,
    ReachTolerance,
    check_timing,
    plan_chunk,
)

KIN = PiperKinematics()
DESCRIPTION = load_description()
MAX_SPEED = np.array([DESCRIPTION.max_speed(n) for n in DESCRIPTION.arm_joint_names] + [0.1])
HOME = np.array(HOME_ARM_POSITIONS)


def inside(_position):
    return None


def chunk(actions, space="ee_delta@1", stamp=10.0, period=0.1):
    actions = np.asarray(actions, dtype=float)
    return Chunk(stamp, space, actions.shape[0], actions.shape[1], period, actions.ravel())


def plan(c, workspace=inside, reach=EXACT_REACH, tool_orientation="free"):
    return plan_chunk(c, HOME, KIN, MAX_SPEED, DESCRIPTION.gripper_max_opening, workspace, reach, tool_orientation)


def turn_past_joint5_limit(past_rad: float) -> Chunk:
    """One ee_delta row from joint5's limit to the pose joint5 `past_rad` further would give."""
    return chunk(delta_row_past_joint5_limit(KIN, past_rad))


def plan_from_joint5_limit(c, reach):
    return plan_chunk(c, on_joint5_limit(KIN), KIN, MAX_SPEED, DESCRIPTION.gripper_max_opening, inside, reach)


def test_a_delta_chunk_moves_the_tool_by_the_deltas():
    planned = plan(chunk([[0.01, 0, 0, 0, 0, 0, 0.05]] * 5))
    start = KIN.forward(HOME)[:3, 3]
    assert planned.tcp[-1] == pytest.approx(start + [0.05, 0, 0], abs=1e-3)
    assert planned.targets[:, 6] == pytest.approx([0.05] * 5)


def test_a_fully_open_gripper_survives_float32_rounding():
    opening = float(np.float32(DESCRIPTION.gripper_max_opening))  # what an ActionChunk carries
    assert opening > DESCRIPTION.gripper_max_opening
    planned = plan(chunk([[0, 0, 0, 0, 0, 0, opening]]))
    assert planned.targets[0, 6] == DESCRIPTION.gripper_max_opening


def test_joint_chunks_pass_straight_through():
    rows = np.tile([*HOME, 0.03], (3, 1))
    rows[:, 0] += [0.01, 0.02, 0.03]
    assert plan(chunk(rows, "joint_absolute@1")).targets == pytest.approx(rows)


@pytest.mark.parametrize("c, reason", [
    (chunk([[0] * 7], "ee_velocity@1"), "unknown action space 'ee_velocity@1'"),
    (Chunk(10.0, "ee_delta@1", 2, 6, 0.1, np.zeros(12)), "ee_delta@1 has 7 dims, the chunk says 6"),
    (Chunk(10.0, "ee_delta@1", 3, 7, 0.1, np.zeros(14)), "14 values for horizon 3 x dim 7"),
    (chunk([[0, 0, np.nan, 0, 0, 0, 0]]), "NaN/Inf"),
    (chunk([[0.5, 0, 0, 0, 0, 0, 0]]), "step 0: no IK solution"),
    (chunk([[0, 0, 0, 0, 0, 0, 0.2]]), "step 0: gripper opening 0.2000 m outside"),
    (chunk(np.tile([*HOME, 0.0], (1, 1)) + [[1.0, 0, 0, 0, 0, 0, 0]], "joint_absolute@1", period=0.1),
     "step 0: joint1 would move 1.000 rad in 0.1 s"),
])
def test_a_bad_chunk_is_rejected_whole_with_its_reason(c, reason):
    with pytest.raises(ChunkRejected, match=reason.replace("(", r"\(").replace(")", r"\)")):
        plan(c)


def test_a_row_a_hair_past_a_joint_limit_is_followed_at_the_nearest_reachable_pose():
    planned = plan_from_joint5_limit(turn_past_joint5_limit(0.005), ReachTolerance(0.003, 0.0175))
    assert planned.near_rows == 1
    assert planned.targets[0, 4] <= KIN.upper[4]  # the joint stays within its limit


def test_a_row_past_a_joint_limit_by_more_than_the_tolerance_rejects_the_chunk():
    with pytest.raises(ChunkRejected, match="step 0: no IK solution .* followed up to 3.0 mm, 1.0 deg"):
        plan_from_joint5_limit(turn_past_joint5_limit(0.05), ReachTolerance(0.003, 0.0175))


def test_without_a_reach_tolerance_only_exact_solutions_are_followed():
    with pytest.raises(ChunkRejected, match="step 0: no IK solution"):
        plan_from_joint5_limit(turn_past_joint5_limit(0.005), EXACT_REACH)


def tilting_rows(rad_per_row: float, rows: int = 5) -> Chunk:
    """ee_delta rows that only tilt the tool about base y: a policy's drift in dry, row by row."""
    actions = np.zeros((rows, 7))
    actions[:, 4], actions[:, 6] = rad_per_row, 0.03
    return chunk(actions)


# Above a drawer handle of variant B, tool down: joint5 is at 1.06 of its 1.22 rad.
OVER_THE_HANDLE = KIN.inverse(pose_matrix([0.368, -0.207, 0.04], top_down_rotation(0.0)), HOME).q


def plan_over_the_handle(c, tool_orientation):
    return plan_chunk(c, OVER_THE_HANDLE, KIN, MAX_SPEED, DESCRIPTION.gripper_max_opening, inside, EXACT_REACH,
                      tool_orientation)


def test_a_tool_tilted_row_by_row_meets_joint5_s_limit_when_orientation_is_free():
    with pytest.raises(ChunkRejected, match="step 3: no IK solution"):
        plan_over_the_handle(tilting_rows(0.03), "free")


def test_top_down_keeps_the_tool_pointing_down_with_its_heading_and_position():
    planned = plan_over_the_handle(tilting_rows(0.03), "top_down")
    start = KIN.forward(OVER_THE_HANDLE)
    for target in planned.targets:
        reached = KIN.forward(target[:6])
        assert reached[:3, :3] == pytest.approx(start[:3, :3], abs=1e-3)
        assert reached[:3, 3] == pytest.approx(start[:3, 3], abs=1e-3)


def test_top_down_still_follows_the_rows_heading():
    actions = np.zeros((4, 7))
    actions[:, 5], actions[:, 6] = 0.05, 0.03  # drz: turn about the vertical
    free_final = KIN.forward(plan(chunk(actions)).targets[-1, :6])[:3, :3]
    down = plan(chunk(actions), tool_orientation="top_down")
    assert KIN.forward(down.targets[-1, :6])[:3, :3] == pytest.approx(free_final, abs=1e-3)  # HOME is top-down


def test_an_unknown_tool_orientation_is_refused():
    with pytest.raises(ValueError, match="tool_orientation must be one of free, top_down"):
        plan_over_the_handle(tilting_rows(0.0), "level")


def test_a_chunk_leaving_the_workspace_is_rejected():
    def below_table(position):
        return "TCP below the table" if position[2] < 0.10 else None

    with pytest.raises(ChunkRejected, match="step 3: TCP below the table"):
        plan(chunk([[0, 0, -0.006, 0, 0, 0, 0]] * 5), below_table)


def test_a_pose_outside_the_workspace_is_refused_before_inverse_kinematics_runs():
    # IK spends every iteration on a pose it cannot reach, under the executor's lock (the control loop waits).
    class CountingKinematics(PiperKinematics):
        calls = 0

        def inverse(self, *args, **kwargs):
            CountingKinematics.calls += 1
            return super().inverse(*args, **kwargs)

    def box(position):
        return "tcp x outside the box" if abs(position[0]) > 1.0 else None

    with pytest.raises(ChunkRejected, match="step 0: tcp x outside the box"):
        plan_chunk(chunk([[1000.0, 0, 0, 0, 0, 0, 0]] * 10), HOME, CountingKinematics(), MAX_SPEED,
                   DESCRIPTION.gripper_max_opening, box)
    assert CountingKinematics.calls == 0


@pytest.mark.parametrize("stamp, reason", [(8.0, "chunk is 2.000 s old"), (10.5, "stamped 0.500 s in the future")])
def test_stale_and_future_chunks_are_rejected(stamp, reason):
    with pytest.raises(ChunkRejected, match=reason):
        check_timing(chunk([[0] * 7], stamp=stamp), now_s=10.0, max_age_s=1.0, max_future_s=0.05)
