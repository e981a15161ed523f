"""The Piper firmware's arm_status, read as a verdict: e-stop, hold, or go on (ROS-free)."""

from __future__ import annotations

import dataclasses

import pytest

from ssm_vla_policy.execution.firmware_status import ARM_STATUS_CODES, ArmStatus, Severity, assess

NORMAL = ArmStatus()


def test_a_normal_status_is_ok_with_nothing_to_say():
    verdict = assess(NORMAL)
    assert verdict.severity is Severity.OK and verdict.reason == "" and verdict.limited_joints == ()


def test_standby_before_the_first_command_is_ours_too():
    assert assess(dataclasses.replace(NORMAL, ctrl_mode=0x00)).severity is Severity.OK


@pytest.mark.parametrize("code, words", [(0x01, "emergency stop"), (0x05, "joint communication error"),
                                         (0x07, "collision detected"), (0x0E, "over temperature")])
def test_a_stopping_firmware_error_latches_the_estop_and_is_named(code, words):
    verdict = assess(dataclasses.replace(NORMAL, arm_status=code))
    assert verdict.severity is Severity.ESTOP and f"0x{code:02X}" in verdict.reason and words in verdict.reason


@pytest.mark.parametrize("code, words", [(0x02, "no IK solution"), (0x04, "exceeds a limit"),
                                         (0x06, "brake"), (0x0B, "teach")])
def test_a_status_the_arm_recovers_from_holds(code, words):
    verdict = assess(dataclasses.replace(NORMAL, arm_status=code))
    assert verdict.severity is Severity.HOLD and words in verdict.reason


def test_an_unknown_status_code_is_read_as_an_error():
    unknown = max(ARM_STATUS_CODES) + 1
    verdict = assess(dataclasses.replace(NORMAL, arm_status=unknown))
    assert verdict.severity is Severity.ESTOP and "unknown code" in verdict.reason


def test_a_joint_that_lost_its_bus_latches_the_estop_naming_the_joint():
    verdict = assess(dataclasses.replace(NORMAL, communication_error=(False, False, True, False, False, False)))
    assert verdict.severity is Severity.ESTOP and "communication error on joint3" in verdict.reason


@pytest.mark.parametrize("mode, words", [(0x02, "teach"), (0x03, "Ethernet"), (0x05, "remote control"),
                                         (0x42, "unknown")])
def test_another_controller_in_charge_holds(mode, words):
    verdict = assess(dataclasses.replace(NORMAL, ctrl_mode=mode))
    assert verdict.severity is Severity.HOLD and words in verdict.reason and "another controller" in verdict.reason


def test_joints_flagged_at_an_angle_limit_are_named_and_limited_but_do_not_stop_the_arm():
    verdict = assess(dataclasses.replace(NORMAL, err_code=0x06, angle_limit=(False, True, True, False, False, False)))
    assert verdict.severity is Severity.OK and verdict.limited_joints == (1, 2)
    assert "joint2, joint3 at an angle limit" in verdict.reason


def test_an_error_code_with_no_joint_flagged_holds():
    verdict = assess(dataclasses.replace(NORMAL, err_code=0x4000))
    assert verdict.severity is Severity.HOLD and "err_code 0x4000" in verdict.reason


def test_the_worst_finding_wins_and_every_finding_is_named():
    verdict = assess(dataclasses.replace(NORMAL, arm_status=0x07, ctrl_mode=0x02))
    assert verdict.severity is Severity.ESTOP
    assert "collision" in verdict.reason and "teach" in verdict.reason
