"""The command rules of the Piper driver interface the bridge enforces (ROS-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piper_sim_bridge.driver_interface import (
    CommandRejected,
    command_layout_problem,
    joint_state_fields,
    parse_joint_command,
)
from piper_sim_bridge.world import JointTarget, RobotState
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.description import HOME_ARM_POSITIONS, load_description

DESCRIPTION = load_description()
PREVIOUS = JointTarget(np.array(HOME_ARM_POSITIONS), 0.02, 0.5, 5.0)
NAMES = list(DRIVER_JOINT_NAMES)
GOOD = [0.1, 1.0, -1.0, 0.2, 0.3, 0.4, 0.05]


def parse(names=NAMES, positions=GOOD, velocities=(), efforts=()):
    return parse_joint_command(names, list(positions), list(velocities), list(efforts), DESCRIPTION, PREVIOUS)


def test_a_full_command_sets_every_joint_and_the_gripper():
    target = parse()
    assert target.arm.tolist() == GOOD[:6] and target.gripper == 0.05


def test_arm_joints_are_matched_by_name_and_the_gripper_read_from_index_six():
    order = [5, 4, 3, 2, 1, 0, 6]
    target = parse([NAMES[i] for i in order], [GOOD[i] for i in order])
    assert target.arm.tolist() == GOOD[:6] and target.gripper == 0.05


def test_the_gripper_is_read_from_index_six_whatever_its_name_as_the_driver_does():
    names = ["gripper", *NAMES[1:6], "joint1"]
    target = parse(names, [GOOD[6], *GOOD[1:6], 0.03])
    assert target.gripper == 0.03 and target.arm[0] == 0.03  # joint1's value went to the gripper too
    assert "index 6, which holds 'joint1'" in command_layout_problem(names)


def test_the_canonical_layout_has_no_layout_problem():
    assert command_layout_problem(NAMES) is None


def test_a_command_without_a_seventh_position_closes_the_gripper_as_the_driver_does():
    assert parse(NAMES[:6], GOOD[:6]).gripper == 0.0


def test_a_command_without_velocities_moves_at_full_speed_as_the_driver_does():
    assert parse().speed_fraction == 1.0


def test_the_gripper_entry_carries_speed_percent_and_force():
    target = parse(velocities=[0] * 6 + [40], efforts=[0] * 6 + [10.0])
    assert target.speed_fraction == pytest.approx(0.4)
    assert target.gripper_force == pytest.approx(10.0)  # effort clipped to 3, the top of the range


@pytest.mark.parametrize("names, positions, velocities, reason", [
    (NAMES[:5] + ["gripper"], GOOD[:5] + [0.05], (), "missing arm joint"),
    (NAMES[:6] + ["joint9"], GOOD, (), "unknown joint name"),
    (NAMES[:6] + ["joint1"], GOOD, (), "repeated joint names"),
    (NAMES, GOOD[:6], (), "7 names but 6 positions"),
    (NAMES, GOOD, [1.0] * 3, "7 names but 3 velocity"),
    (NAMES, GOOD[:2] + [math.nan] + GOOD[3:], (), "non-finite position"),
    (NAMES, GOOD[:6] + [math.inf], (), "non-finite position"),
    (NAMES, [3.0] + GOOD[1:], (), "joint1 target 3.0000 rad outside"),
    (NAMES, GOOD[:4] + [1.3] + GOOD[5:], (), "joint5 target"),
    (NAMES, GOOD[:6] + [0.08], (), r"gripper opening 0.0800 m \(position\[6\]\) outside"),
    (NAMES, GOOD[:6] + [-0.01], (), "gripper opening"),
    (NAMES, GOOD, [0.0] * 6 + [150.0], r"speed percent 150.0 \(velocity\[6\]\) outside"),
])
def test_a_bad_command_is_rejected_whole_with_its_reason(names, positions, velocities, reason):
    with pytest.raises(CommandRejected, match=reason):
        parse(names, positions, velocities)


def test_joint_states_carry_seven_positions_six_velocities_and_seven_efforts_as_the_driver_does():
    state = RobotState(np.arange(6.0), np.ones(6), np.full(6, 2.0), 0.04, 0.0, 1.5)
    names, position, velocity, effort = joint_state_fields(state)
    assert names == NAMES and position == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 0.04]
    assert len(velocity) == 6 and effort == [2.0] * 6 + [1.5]
