"""The command rules of the Piper driver interface the bridge enforces (ROS-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piper_sim_bridge.driver_interface import FirmwareFault, JointStateFault, arm_status_fields, faulted_joint_state, joint_state_fields
from piper_sim_bridge.sim_bridge_node import fault_from_parameters
from piper_sim_bridge.world import RobotState
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.description import HOME_ARM_POSITIONS, load_description
from ssm_vla_ros.driver_commands import CommandRejected, JointTarget, command_layout_problem, parse_joint_command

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
    names, position, velocity, effort = joint_state_fields(state, DESCRIPTION.gripper_max_opening)
    assert names == NAMES and position == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 0.04]
    assert len(velocity) == 6 and effort == [2.0] * 6 + [1.5]


@pytest.mark.parametrize("pushed", [0.0905, -0.004])
def test_the_gripper_reads_within_its_stroke_when_contact_pushes_the_sim_fingers_past_it(pushed):
    state = RobotState(np.zeros(6), np.zeros(6), np.zeros(6), pushed, 0.0, 0.0)
    opening = joint_state_fields(state, DESCRIPTION.gripper_max_opening)[1][6]
    assert opening == min(max(pushed, 0.0), DESCRIPTION.gripper_max_opening)



def _resting(arm) -> RobotState:
    return RobotState(np.array(arm, dtype=float), np.zeros(6), np.zeros(6), 0.02, 0.0, 0.0)


def test_arm_status_is_standby_until_an_enabled_arm_takes_a_command_then_can_command_mode():
    state, target = _resting(HOME_ARM_POSITIONS), JointTarget(np.array(HOME_ARM_POSITIONS), 0.02)
    before = arm_status_fields(state, target, DESCRIPTION, True, False, FirmwareFault())
    after = arm_status_fields(state, target, DESCRIPTION, True, True, FirmwareFault())
    assert (before["ctrl_mode"], after["ctrl_mode"]) == (0x00, 0x01)
    assert after["arm_status"] == 0 and after["err_code"] == 0 and after["motion_status"] == 0  # reached
    assert not any(after[f"joint_{i}_angle_limit"] or after[f"communication_status_joint_{i}"] for i in range(1, 7))


def test_arm_status_says_not_reached_while_the_arm_is_on_its_way():
    target = JointTarget(np.array(HOME_ARM_POSITIONS) + [0.3, 0, 0, 0, 0, 0], 0.02)
    fields = arm_status_fields(_resting(HOME_ARM_POSITIONS), target, DESCRIPTION, True, True, FirmwareFault())
    assert fields["motion_status"] == 1


def test_the_power_on_rest_pose_is_not_flagged_but_a_joint_pushed_past_its_limit_is():
    rest = np.zeros(6)
    target = JointTarget(rest, 0.0)
    assert not arm_status_fields(_resting(rest), target, DESCRIPTION, False, False, FirmwareFault())["joint_2_angle_limit"]
    pushed = rest.copy()
    pushed[1] = -0.05  # joint2's lower limit is 0
    assert arm_status_fields(_resting(pushed), target, DESCRIPTION, False, False, FirmwareFault())["joint_2_angle_limit"]


def test_an_injected_fault_is_reported_over_the_real_status():
    fault = FirmwareFault(arm_status=0x07, err_code=0x0100, ctrl_mode=0x02, angle_limit_joints=(3,),
                          communication_joints=(1, 6))
    fields = arm_status_fields(_resting(HOME_ARM_POSITIONS), JointTarget(np.array(HOME_ARM_POSITIONS), 0.02),
                               DESCRIPTION, True, True, fault)
    assert (fields["arm_status"], fields["err_code"], fields["ctrl_mode"]) == (0x07, 0x0100, 0x02)
    assert fields["joint_3_angle_limit"] and not fields["joint_2_angle_limit"]
    assert fields["communication_status_joint_1"] and fields["communication_status_joint_6"]


FAULT_DEFAULTS = {"fault_arm_status": 0, "fault_err_code": 0, "fault_ctrl_mode": -1, "fault_angle_limit_joints": "",
                  "fault_communication_joints": ""}


def test_the_fault_parameters_default_to_no_fault():
    assert fault_from_parameters(FAULT_DEFAULTS) == FirmwareFault()


@pytest.mark.parametrize("name, value", [("fault_arm_status", 256), ("fault_ctrl_mode", -2),
                                         ("fault_angle_limit_joints", "2,7"), ("fault_communication_joints", "x")])
def test_a_bad_fault_parameter_is_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        fault_from_parameters({**FAULT_DEFAULTS, name: value})


def _state_fields():
    return joint_state_fields(_resting(HOME_ARM_POSITIONS), DESCRIPTION.gripper_max_opening)


def test_without_a_joint_state_fault_the_state_is_published_as_measured():
    assert faulted_joint_state(JointStateFault(), *_state_fields()) == _state_fields()


def test_a_dropped_joint_state_is_not_published():
    assert faulted_joint_state(JointStateFault("drop"), *_state_fields()) is None


def test_a_nan_fault_makes_only_its_joints_position_nan():
    names, position, velocity, effort = faulted_joint_state(JointStateFault("nan", "joint3"), *_state_fields())
    i = names.index("joint3")
    assert math.isnan(position[i]) and all(math.isfinite(v) for k, v in enumerate(position) if k != i)
    assert (names, velocity, effort) == (_state_fields()[0], _state_fields()[2], _state_fields()[3])


def test_a_missing_joint_fault_leaves_the_joint_out_of_every_field():
    names, position, velocity, effort = faulted_joint_state(JointStateFault("missing_joint", "joint3"),
                                                            *_state_fields())
    full = _state_fields()
    assert "joint3" not in names and len(names) == len(full[0]) - 1
    assert (len(position), len(velocity), len(effort)) == (len(full[1]) - 1, len(full[2]) - 1, len(full[3]) - 1)
    assert position[names.index("joint4")] == full[1][full[0].index("joint4")]


@pytest.mark.parametrize("kind, joint", [("stall", "joint3"), ("nan", "joint9")])
def test_a_bad_joint_state_fault_is_refused_naming_what_is_allowed(kind, joint):
    with pytest.raises(ValueError, match="drop" if kind == "stall" else "joint1"):
        JointStateFault(kind, joint)


def test_what_the_executor_writes_the_driver_reads_back_as_the_same_target():
    from ssm_vla_ros.driver_commands import joint_command_fields

    command = [0.1, 1.2, -0.9, 0.05, 0.6, -0.3, 0.042]
    names, position, velocity = joint_command_fields(command)
    target = parse_joint_command(names, position, velocity, [], DESCRIPTION, PREVIOUS)
    assert command_layout_problem(names) is None
    assert np.allclose(target.arm, command[:6]) and target.gripper == pytest.approx(command[6])
    assert target.speed_fraction == 1.0 and target.gripper_force == PREVIOUS.gripper_force


def test_a_joint_command_of_the_wrong_length_is_not_encoded():
    from ssm_vla_ros.driver_commands import joint_command_fields

    with pytest.raises(ValueError, match="7 values"):
        joint_command_fields([0.0] * 6)
