"""The frame tree robot_state publishes: one transform per URDF joint, agreeing with the executor's kinematics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from ssm_vla.robot.description import BASE_FRAME, CAMERA_OPTICAL_FRAMES, TCP_FRAME, HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla.robot.transforms import FrameTransform, RobotTransforms


@pytest.fixture(scope="module")
def transforms() -> RobotTransforms:
    return RobotTransforms()


def matrix(t: FrameTransform) -> np.ndarray:
    x, y, z, w = t.rotation_xyzw
    out = np.eye(4)
    out[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
    out[:3, 3] = t.translation
    return out


def chain_to(frame: str, all_transforms: list[FrameTransform]) -> np.ndarray:
    """base_link -> frame, composed from the parent -> child transforms."""
    by_child = {t.child: t for t in all_transforms}
    pose = np.eye(4)
    while frame != BASE_FRAME:
        step = by_child[frame]
        pose = matrix(step) @ pose
        frame = step.parent
    return pose


def test_every_link_hangs_from_base_link_once(transforms):
    tree = transforms.static_transforms() + transforms.joint_transforms(np.zeros(6), 0.0)
    children = [t.child for t in tree]
    assert len(children) == len(set(children))
    assert set(children) | {BASE_FRAME} == set(transforms.links)
    for t in tree:
        chain_to(t.child, tree)  # reaches base_link without a missing parent


def test_the_tool_frame_is_where_the_executors_forward_kinematics_puts_it(transforms):
    kinematics = PiperKinematics()
    rng = np.random.default_rng(0)
    limits = [(j.lower, j.upper) for j in kinematics.description.arm]
    for _ in range(20):
        q = np.array([rng.uniform(lo, hi) for lo, hi in limits])
        tree = transforms.static_transforms() + transforms.joint_transforms(q, 0.03)
        np.testing.assert_allclose(chain_to(TCP_FRAME, tree), kinematics.forward(q), atol=1e-9)


def test_the_cameras_optical_frames_are_static_with_their_mounts(transforms):
    static_children = {t.child for t in transforms.static_transforms()}
    assert set(CAMERA_OPTICAL_FRAMES.values()) <= static_children
    assert TCP_FRAME in static_children


def test_only_the_joints_that_move_are_in_the_joint_transforms(transforms):
    moving = {t.child for t in transforms.joint_transforms(np.zeros(6), 0.0)}
    assert moving == {f"link{i}" for i in range(1, 9)}


def test_each_finger_travels_half_the_opening(transforms):
    def fingers(opening):
        return {t.child: t.translation for t in transforms.joint_transforms(np.array(HOME_ARM_POSITIONS), opening)}

    closed, open_ = fingers(0.0), fingers(0.06)
    for link in ("link7", "link8"):
        assert np.linalg.norm(open_[link] - closed[link]) == pytest.approx(0.03, abs=1e-12)
    assert np.linalg.norm(open_["link7"] - open_["link8"]) == pytest.approx(
        np.linalg.norm(closed["link7"] - closed["link8"]) + 0.06, abs=1e-12)


def test_rotations_are_unit_quaternions(transforms):
    for t in transforms.static_transforms() + transforms.joint_transforms(np.full(6, 0.3), 0.02):
        assert np.linalg.norm(t.rotation_xyzw) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("arm, opening", [(np.zeros(5), 0.0), (np.array([0, 0, np.nan, 0, 0, 0]), 0.0),
                                          (np.zeros(6), float("inf"))])
def test_a_malformed_state_gives_no_transforms(transforms, arm, opening):
    with pytest.raises(ValueError, match="arm positions|finite"):
        transforms.joint_transforms(arm, opening)
