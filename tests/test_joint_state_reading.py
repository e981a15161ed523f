"""Reading the driver's joints by name from a sensor_msgs/JointState (ssm_vla.interface.joint_positions)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from ssm_vla.interface import ARM_JOINT_NAMES, DRIVER_JOINT_NAMES, JointStateError, joint_positions

VALUES = {"joint1": 0.1, "joint2": 0.2, "joint3": 0.3, "joint4": 0.4, "joint5": 0.5, "joint6": 0.6, "gripper": 0.07}


def state(names, positions=None) -> JointState:
    return JointState(name=list(names), position=[VALUES[n] for n in names] if positions is None else positions)


def test_positions_come_in_the_wanted_order_whatever_the_message_order():
    shuffled = ["gripper", "joint4", "joint1", "joint6", "joint3", "joint5", "joint2"]
    got = joint_positions(state(shuffled))
    assert got.dtype == np.float64
    assert got.tolist() == [VALUES[n] for n in DRIVER_JOINT_NAMES]


def test_other_names_can_be_asked_for_and_extra_joints_are_passed_over():
    msg = state(["gripper", "joint2", "joint1", "joint3", "joint4", "joint5", "joint6"])
    msg.name.append("camera_tilt")
    msg.position.append(9.0)
    assert joint_positions(msg, ARM_JOINT_NAMES).tolist() == [VALUES[n] for n in ARM_JOINT_NAMES]


def test_a_rosbags_message_with_an_array_of_positions_reads_the_same():
    names = list(reversed(DRIVER_JOINT_NAMES))
    deserialised = SimpleNamespace(name=names, position=np.array([VALUES[n] for n in names]))
    assert joint_positions(deserialised).tolist() == [VALUES[n] for n in DRIVER_JOINT_NAMES]


def test_missing_joints_are_named():
    with pytest.raises(JointStateError, match=r"^joint state without joint3, gripper$"):
        joint_positions(state(["joint1", "joint2", "joint4", "joint5", "joint6"]))


def test_an_arm_only_state_is_enough_when_only_the_arm_is_wanted():
    assert joint_positions(state(ARM_JOINT_NAMES), ARM_JOINT_NAMES).shape == (6,)
    with pytest.raises(JointStateError, match="without gripper"):
        joint_positions(state(ARM_JOINT_NAMES))


def test_nan_and_inf_positions_name_their_joints():
    positions = [VALUES[n] for n in DRIVER_JOINT_NAMES]
    positions[2], positions[6] = float("nan"), float("inf")
    with pytest.raises(JointStateError, match=r"NaN/Inf positions: joint3=nan, gripper=inf$"):
        joint_positions(state(DRIVER_JOINT_NAMES, positions))


def test_fewer_positions_than_names_is_refused():
    with pytest.raises(JointStateError, match=r"^joint state with 6 positions for 7 names$"):
        joint_positions(state(DRIVER_JOINT_NAMES, [0.0] * 6))


def test_a_state_without_positions_is_refused():
    with pytest.raises(JointStateError, match="0 positions for 7 names"):
        joint_positions(state(DRIVER_JOINT_NAMES, []))


def test_a_joint_named_twice_is_refused_as_ambiguous():
    names = list(DRIVER_JOINT_NAMES) + ["joint2"]
    with pytest.raises(JointStateError, match=r"names joint2 more than once"):
        joint_positions(state(names, [0.0] * len(names)))


def test_the_error_is_a_value_error():
    assert issubclass(JointStateError, ValueError)  # callers that catch ValueError keep working
