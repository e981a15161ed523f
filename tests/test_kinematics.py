"""Pinocchio kinematics of the Piper: FK agrees with the simulator, IK is honest about what it reaches."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from joint_limit_poses import on_joint5_limit, pose_past_joint5_limit
from piper_sim_bridge.world import PiperWorld
from ssm_vla.robot.description import CAMERA_OPTICAL_FRAMES, HOME_ARM_POSITIONS, TCP_FRAME
from ssm_vla.robot.kinematics import PiperKinematics, nearest_top_down, pose_matrix, top_down_rotation

FRAMES = (TCP_FRAME, *CAMERA_OPTICAL_FRAMES.values(), "link7", "link8")
HOME = np.array(HOME_ARM_POSITIONS)
# The IK's default tolerances.
POSITION_TOLERANCE = 5e-4
ROTATION_TOLERANCE = 5e-3


@pytest.fixture(scope="module")
def kinematics():
    return PiperKinematics()


@pytest.fixture(scope="module")
def world():
    world = PiperWorld()
    yield world
    world.close()


def position_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def rotation_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(a[:3, :3].T @ b[:3, :3])))


def in_limit_configurations(kinematics, seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(kinematics.lower, kinematics.upper) for _ in range(count)]


def near_home_configurations(kinematics, seed: int, count: int, spread: float = 0.6) -> list[np.ndarray]:
    """The tabletop workspace the tasks use: HOME perturbed by up to `spread` rad per joint."""
    rng = np.random.default_rng(seed)
    return [np.clip(HOME + rng.uniform(-spread, spread, 6), kinematics.lower, kinematics.upper) for _ in range(count)]


def assert_solves(kinematics, result, target):
    assert result.success, f"position error {result.position_error:.2e} m, rotation {result.rotation_error:.2e} rad"
    reached = kinematics.forward(result.q)
    assert position_error(reached, target) < POSITION_TOLERANCE
    assert rotation_error(reached, target) < ROTATION_TOLERANCE


def test_forward_kinematics_matches_pybullet_for_every_named_frame(kinematics, world):
    rng = np.random.default_rng(7)
    for q in in_limit_configurations(kinematics, seed=1, count=20):
        opening = float(rng.uniform(0.0, 0.07))
        world.reset_robot(q, opening)
        for frame in FRAMES:
            ours, bullet = kinematics.forward(q, frame, opening), world.link_pose(frame)
            assert position_error(ours, bullet) < 1e-6, (frame, q)
            assert rotation_error(ours, bullet) < 1e-6, (frame, q)


def test_forward_kinematics_at_home_points_the_tool_down_above_the_table(kinematics):
    tcp = kinematics.forward(HOME)
    assert tcp[:3, 3] == pytest.approx([0.25, 0.0, 0.12], abs=0.005)
    assert tcp[:3, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-3)


def test_ik_reaches_poses_across_the_tabletop_workspace_from_home(kinematics):
    for q in near_home_configurations(kinematics, seed=2, count=20):
        target = kinematics.forward(q)
        assert_solves(kinematics, kinematics.inverse(target, HOME), target)


def test_ik_from_home_reaches_the_pose_of_any_in_limit_configuration(kinematics):
    unreached = []
    for q in in_limit_configurations(kinematics, seed=3, count=20):
        target = kinematics.forward(q)
        result = kinematics.inverse(target, HOME)
        if not result.success:
            unreached.append((np.round(q, 2).tolist(), round(result.position_error, 3)))
    assert not unreached


def test_ik_answers_stay_within_the_joint_limits(kinematics):
    rng = np.random.default_rng(4)
    targets = [kinematics.forward(q) for q in in_limit_configurations(kinematics, seed=4, count=15)]
    targets += [pose_matrix(rng.uniform([-0.8, -0.8, -0.3], [0.8, 0.8, 0.9]), top_down_rotation(rng.uniform(-3, 3)))
                for _ in range(15)]
    for target in targets:
        q = kinematics.inverse(target, HOME).q
        assert np.all(kinematics.lower <= q) and np.all(q <= kinematics.upper)


def test_ik_reports_a_target_out_of_reach_as_a_failure_with_its_error(kinematics):
    target = pose_matrix([1.5, 0.0, 0.2], top_down_rotation())
    result = kinematics.inverse(target, HOME)
    assert not result.success
    assert result.position_error > 0.5
    assert position_error(kinematics.forward(result.q), target) > 0.5


def test_ik_never_claims_success_with_a_wrong_pose(kinematics):
    # Poses near ones the arm can take, nudged by up to 5 cm and 0.5 rad: some reachable, some not.
    rng = np.random.default_rng(5)
    outcomes = []
    for q in in_limit_configurations(kinematics, seed=5, count=40):
        target = kinematics.forward(q)
        target = pose_matrix(target[:3, 3] + rng.uniform(-0.05, 0.05, 3),
                             target[:3, :3] @ pin.exp3(rng.uniform(-0.3, 0.3, 3)))
        result = kinematics.inverse(target, HOME)
        outcomes.append(result.success)
        if result.success:
            assert_solves(kinematics, result, target)
        else:
            assert result.position_error >= POSITION_TOLERANCE or result.rotation_error >= ROTATION_TOLERANCE
    assert any(outcomes) and not all(outcomes)  # both branches were exercised


def test_a_solve_that_stalls_against_a_joint_limit_stops_early(kinematics):
    on_limit, target = on_joint5_limit(kinematics), pose_past_joint5_limit(kinematics, 0.01)
    result = kinematics._solve(target, on_limit, rest=HOME)
    assert not result.success and result.iterations < 50  # measured: best at iteration 5, stopped 20 later
    longer = kinematics._solve(target, on_limit, rest=HOME, max_iterations=200)
    assert longer.position_error == result.position_error  # no better answer was left to find


def test_a_near_miss_within_good_enough_skips_the_restarts_and_is_still_no_success(kinematics):
    on_limit, target = on_joint5_limit(kinematics), pose_past_joint5_limit(kinematics, 0.01)
    near = kinematics.inverse(target, on_limit, rest=HOME, good_enough=(0.003, 0.0175))
    assert not near.success and near.position_error < 0.003
    assert np.all(kinematics.lower <= near.q) and np.all(near.q <= kinematics.upper)
    # the same answer as the warm-started solve alone: no restart ran
    assert np.array_equal(near.q, kinematics._solve(target, on_limit, rest=HOME).q)


@pytest.mark.parametrize("x", [0.15, 0.25, 0.35])
@pytest.mark.parametrize("y", [-0.2, 0.0, 0.2])
def test_top_down_grasps_are_reachable_just_above_the_table(kinematics, x, y):
    # Fingers across the radial direction: joint6 near zero, as the scripted experts grasp.
    target = pose_matrix([x, y, 0.03], top_down_rotation(np.arctan2(y, x) + np.pi / 2))
    assert_solves(kinematics, kinematics.inverse(target, HOME), target)


def test_top_down_rotation_points_the_tool_down_with_the_fingers_along_the_yaw():
    R = top_down_rotation(0.3)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert R[:, 2] == pytest.approx([0.0, 0.0, -1.0])
    assert R[:, 0] == pytest.approx([np.cos(0.3), np.sin(0.3), 0.0])


def test_pose_matrix_puts_position_and_rotation_in_a_homogeneous_transform():
    R = top_down_rotation(1.0)
    T = pose_matrix([0.1, 0.2, 0.3], R)
    assert np.array_equal(T[:3, :3], R) and np.array_equal(T[:3, 3], [0.1, 0.2, 0.3])
    assert np.array_equal(T[3], [0, 0, 0, 1])
    assert np.array_equal(pose_matrix([1, 2, 3])[:3, :3], np.eye(3))


def test_the_nearest_top_down_rotation_keeps_the_heading_and_takes_out_the_tilt():
    heading = top_down_rotation(0.7)
    tilted = pin.exp3(np.array([0.12, -0.08, 0.0])) @ heading
    assert nearest_top_down(heading) == pytest.approx(heading, abs=1e-12)
    assert nearest_top_down(tilted) == pytest.approx(heading, abs=0.02)
    nearest = nearest_top_down(tilted)
    assert np.linalg.det(nearest) == pytest.approx(1.0) and nearest[:, 2] == pytest.approx([0, 0, -1])
