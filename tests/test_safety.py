"""The safety layer between a planned trajectory and the driver (ROS-free): one rule at a time, then composed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ssm_vla.config import ConfigError
from ssm_vla.robot.description import (
    FIRMWARE_MAX_JOINT_ACCELERATION,
    FIRMWARE_MAX_JOINT_SPEED,
    HOME_ARM_POSITIONS,
    load_description,
)
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_policy.execution.safety import (
    Action,
    EStop,
    SafetyConfig,
    SafetyLayer,
    Violation,
    Watchdog,
    WorkspaceBox,
    check_acceleration,
    check_finite,
    check_gripper,
    check_joint_limits,
    check_step,
    check_tracking,
    check_velocity,
    check_workspace,
    classify,
)

DESCRIPTION = load_description()
KINEMATICS = PiperKinematics(DESCRIPTION)
HOME = np.array(HOME_ARM_POSITIONS)
DT = 0.005  # the driver's 200 Hz
HOME_TCP = KINEMATICS.forward(HOME)[:3, 3]


def home_with(**joints: float) -> np.ndarray:
    q = HOME.copy()
    for name, value in joints.items():
        q[DESCRIPTION.arm_joint_names.index(name)] = value
    return q


# --- finite ---


def test_finite_values_pass_the_finite_check():
    assert check_finite([*HOME, 0.05], "arm command") is None


def test_nan_and_inf_are_named_by_their_index():
    values = [0.1, 1.0, math.nan, 0.2, 0.3, math.inf]
    assert check_finite(values, "arm command") == Violation(
        "finite", "arm command has non-finite value(s): [2]=nan, [5]=inf"
    )


# --- joint limits ---


def test_the_home_pose_is_within_every_joint_limit():
    assert check_joint_limits(HOME, DESCRIPTION, 0.02) is None


def test_a_joint_inside_its_urdf_limit_but_within_the_margin_is_rejected():
    limits = DESCRIPTION.arm_limits("joint5")
    assert (limits.lower, limits.upper) == (-1.22, 1.22)  # read from the URDF
    assert check_joint_limits(home_with(joint5=1.21), DESCRIPTION, 0.02) == Violation(
        "joint_limits", "joint5 1.2100 rad outside [-1.2000, 1.2000] (limit -1.22..1.22 with 0.02 margin)"
    )


def test_every_joint_outside_its_limits_is_listed():
    violation = check_joint_limits(home_with(joint1=3.0, joint5=-1.3), DESCRIPTION, 0.02)
    assert violation.detail == (
        "joint1 3.0000 rad outside [-2.5980, 2.5980] (limit -2.618..2.618 with 0.02 margin); "
        "joint5 -1.3000 rad outside [-1.2000, 1.2000] (limit -1.22..1.22 with 0.02 margin)"
    )


def test_a_nan_joint_never_passes_the_joint_limits():
    assert check_joint_limits(home_with(joint2=math.nan), DESCRIPTION, 0.0).rule == "joint_limits"


REST = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # the power-on rest pose: on joint2's and joint3's limits


def test_a_joint_outside_the_margin_may_move_back_towards_the_inside():
    step_in = home_with(joint1=0.0, joint2=0.001, joint3=-0.001, joint4=0.0, joint5=0.0, joint6=0.0)
    assert check_joint_limits(step_in, DESCRIPTION, 0.02, previous_q=REST, tolerance_rad=0.01) is None


def test_a_joint_outside_the_margin_may_hold_still_there():
    assert check_joint_limits(REST, DESCRIPTION, 0.02, previous_q=REST, tolerance_rad=0.01) is None


def test_a_joint_outside_the_margin_may_not_move_further_out():
    outwards = [0.0, -0.001, 0.0, 0.0, 0.0, 0.0]
    violation = check_joint_limits(outwards, DESCRIPTION, 0.02, previous_q=REST, tolerance_rad=0.01)
    assert violation is not None and violation.detail.startswith("joint2 -0.0010 rad outside")


def test_returning_is_allowed_only_within_the_tolerance_past_the_hard_limit():
    far, nearer = [0.0, -0.03, 0.0, 0.0, 0.0, 0.0], [0.0, -0.02, 0.0, 0.0, 0.0, 0.0]
    assert check_joint_limits(nearer, DESCRIPTION, 0.02, previous_q=far, tolerance_rad=0.01).rule == "joint_limits"
    assert check_joint_limits(nearer, DESCRIPTION, 0.02, previous_q=far, tolerance_rad=0.025) is None


def test_without_a_previous_command_the_margin_is_the_rule():
    assert check_joint_limits(REST, DESCRIPTION, 0.02).rule == "joint_limits"


def test_the_gripper_may_open_fully_but_no_further():
    assert DESCRIPTION.gripper_max_opening == pytest.approx(0.07)
    assert check_gripper(DESCRIPTION.gripper_max_opening, DESCRIPTION) is None
    assert check_gripper(0.08, DESCRIPTION) == Violation(
        "gripper_limits", "gripper opening 0.0800 m outside [0.0000, 0.0700]"
    )


def test_a_negative_gripper_opening_is_rejected():
    assert check_gripper(-0.01, DESCRIPTION) == Violation(
        "gripper_limits", "gripper opening -0.0100 m outside [0.0000, 0.0700]"
    )


# --- velocity ---


def test_a_speed_under_the_cap_passes_the_velocity_check():
    assert check_velocity(HOME, home_with(joint1=HOME[0] + 2.0 * DT), DT, DESCRIPTION) is None


def test_joint4_is_capped_at_the_firmware_speed_not_at_its_urdf_speed():
    assert DESCRIPTION.arm_limits("joint4").velocity == 3.927 and FIRMWARE_MAX_JOINT_SPEED == 3.0
    q = home_with(joint4=HOME[3] + 3.2 * DT)
    assert check_velocity(HOME, q, DT, DESCRIPTION) == Violation(
        "velocity", "joint4 3.2000 rad/s over 3.0000 rad/s (min(URDF 3.927, firmware 3) x 1)"
    )


def test_a_command_timed_exactly_at_the_speed_cap_passes():
    q = home_with(joint4=HOME[3] - FIRMWARE_MAX_JOINT_SPEED * DT)
    assert check_velocity(HOME, q, DT, DESCRIPTION) is None


def test_the_velocity_scale_lowers_every_speed_limit():
    q = home_with(joint2=HOME[1] + 2.0 * DT)
    assert check_velocity(HOME, q, DT, DESCRIPTION, scale=0.5) == Violation(
        "velocity", "joint2 2.0000 rad/s over 1.5000 rad/s (min(URDF 3.403, firmware 3) x 0.5)"
    )


def test_a_period_that_is_not_positive_is_a_caller_error():
    with pytest.raises(ValueError, match="dt must be a finite period > 0 s, got 0.0"):
        check_velocity(HOME, HOME, 0.0, DESCRIPTION)


# --- acceleration ---


def test_a_constant_speed_passes_the_acceleration_check():
    step = home_with(joint1=HOME[0] + 0.01)
    assert check_acceleration(HOME, step, home_with(joint1=HOME[0] + 0.02), DT, FIRMWARE_MAX_JOINT_ACCELERATION) is None


def test_starting_too_hard_from_rest_breaks_the_firmware_acceleration_limit():
    q = home_with(joint1=HOME[0] + 0.001)  # 0.001 rad in one 5 ms cycle from rest: 40 rad/s^2
    assert check_acceleration(HOME, HOME, q, DT, FIRMWARE_MAX_JOINT_ACCELERATION) == Violation(
        "acceleration", "joint1 40.0000 rad/s^2 over 5.0000 rad/s^2"
    )


# --- step ---


def test_a_small_step_passes_the_step_check():
    assert check_step(HOME, home_with(joint3=HOME[2] + 0.01), 0.05) is None


def test_a_jump_is_caught_by_the_step_rule_even_when_dt_hides_it_from_the_velocity_rule():
    q = home_with(joint3=HOME[2] + 0.3)
    assert check_velocity(HOME, q, 1.0, DESCRIPTION) is None  # a misconfigured 1 s period
    assert check_step(HOME, q, 0.05) == Violation("step", "joint3 moves 0.3000 rad in one command, over 0.0500 rad")


# --- workspace ---


def test_the_tcp_at_home_is_inside_the_default_workspace():
    assert check_workspace(HOME_TCP, WorkspaceBox()) is None


def test_a_tcp_pushed_below_the_table_breaks_the_workspace():
    pushed = KINEMATICS.forward(home_with(joint2=HOME[1] + 0.6))[:3, 3]  # shoulder pitched down
    assert check_workspace(pushed, WorkspaceBox()) == Violation("workspace", "tcp z -0.0206 m outside [0.0200, 0.5500]")


def test_every_axis_outside_the_box_is_listed():
    assert check_workspace([0.7, -0.5, 0.3], WorkspaceBox()).detail == (
        "tcp x 0.7000 m outside [0.0500, 0.5500]; tcp y -0.5000 m outside [-0.4500, 0.4500]"
    )


def test_a_workspace_with_its_bounds_reversed_is_refused():
    with pytest.raises(ConfigError, match=r"workspace x: expected \(min, max\) with min < max"):
        WorkspaceBox(x=(0.5, 0.1))


# --- watchdog ---


def test_a_watchdog_never_fed_is_expired_and_has_no_age():
    watchdog = Watchdog("action_chunk", 0.5)
    assert watchdog.expired(10.0) and watchdog.age(10.0) is None
    assert watchdog.check(10.0) == Violation("action_chunk_timeout", "no action_chunk received yet")


def test_a_watchdog_is_alive_at_exactly_its_timeout_and_expired_just_after():
    watchdog = Watchdog("action_chunk", 0.5)
    watchdog.feed(1.0)
    assert not watchdog.expired(1.5) and watchdog.check(1.5) is None
    assert watchdog.expired(1.5 + 1e-9)


def test_an_expired_watchdog_reports_the_age_of_its_stream():
    watchdog = Watchdog("joint_state", 0.05)
    watchdog.feed(2.0)
    assert watchdog.age(2.06) == pytest.approx(0.06)
    assert watchdog.check(2.06) == Violation("joint_state_timeout", "no joint_state for 0.060 s (timeout 0.050 s)")


def test_an_older_stamp_does_not_move_a_watchdog_back():
    watchdog = Watchdog("joint_state", 0.05)
    watchdog.feed(2.0)
    watchdog.feed(1.0)
    assert watchdog.age(2.01) == pytest.approx(0.01)


def test_a_reset_watchdog_is_expired_until_fed_again():
    watchdog = Watchdog("action_chunk", 0.5)
    watchdog.feed(1.0)
    watchdog.reset()
    assert watchdog.expired(1.0)


# --- e-stop ---


def test_an_estop_latches_across_repeated_checks_until_released():
    estop = EStop()
    assert not estop.active and estop.reason is None
    estop.trigger("workspace: tcp z -0.0206 m outside [0.0200, 0.5500]")
    estop.trigger("a later consequence")
    for _ in range(3):
        assert estop.active and estop.reason == "workspace: tcp z -0.0206 m outside [0.0200, 0.5500]"
    estop.release()
    assert not estop.active and estop.reason is None


# --- configuration ---


def test_an_empty_mapping_gives_the_documented_defaults():
    config = SafetyConfig.from_mapping({})
    assert config == SafetyConfig()
    assert (config.joint_margin_rad, config.chunk_timeout_s, config.state_timeout_s) == (0.02, 0.5, 0.05)
    assert config.workspace == WorkspaceBox(x=(0.05, 0.55), y=(-0.45, 0.45), z_min=0.02, z_max=0.55)


def test_a_mapping_sets_the_nested_workspace_and_dry_run():
    mapping = {"workspace": {"x": [0.1, 0.4], "z_max": 0.3}, "dry_run": True, "chunk_timeout_s": 2}
    config = SafetyConfig.from_mapping(mapping)
    assert config.workspace == WorkspaceBox(x=(0.1, 0.4), z_max=0.3)
    assert config.dry_run and config.chunk_timeout_s == 2.0


def test_an_unknown_key_in_the_safety_mapping_names_the_key():
    with pytest.raises(ConfigError, match=r"safety: unknown key\(s\) max_speed"):
        SafetyConfig.from_mapping({"max_speed": 2.0})


def test_an_unknown_key_in_the_workspace_names_where_it_is():
    with pytest.raises(ConfigError, match=r"safety.workspace: unknown key\(s\) z_floor"):
        SafetyConfig.from_mapping({"workspace": {"z_floor": 0.0}})


def test_a_velocity_scale_above_one_is_refused():
    with pytest.raises(ConfigError, match=r"velocity_scale must be in \[0.01, 1\], got 1.5"):
        SafetyConfig.from_mapping({"velocity_scale": 1.5})


# --- the composed layer ---


def safe_command():
    """joint1 moving at a steady 1 rad/s, commanded every 10 ms."""
    q = home_with(joint1=HOME[0] + 0.02)
    return HOME, home_with(joint1=HOME[0] + 0.01), q, 0.05, 0.01, KINEMATICS.forward(q)[:3, 3]


def test_a_safe_command_has_no_violations_and_is_sent():
    layer = SafetyLayer()
    violations = layer.check_command(*safe_command())
    assert violations == [] and layer.respond(violations) is Action.SEND


def test_a_command_that_breaks_several_rules_reports_every_one_at_once():
    q = home_with(joint3=HOME[2] + 0.3, joint5=1.3)
    violations = SafetyLayer().check_command(HOME, HOME, q, 0.08, DT, [0.25, 0.0, -0.01])
    assert [v.rule for v in violations] == [
        "joint_limits", "gripper_limits", "velocity", "acceleration", "step", "workspace",
    ]
    assert violations[0].detail == "joint5 1.3000 rad outside [-1.2000, 1.2000] (limit -1.22..1.22 with 0.02 margin)"


def test_without_history_the_acceleration_rule_is_skipped():
    q = home_with(joint1=HOME[0] + 0.001)
    assert SafetyLayer().check_command(None, HOME, q, 0.05, DT, HOME_TCP) == []


def test_non_finite_input_reports_only_the_finite_rule_and_latches_the_estop():
    layer = SafetyLayer()
    violations = layer.check_command(HOME, HOME, home_with(joint2=math.nan), 0.05, DT, HOME_TCP)
    assert violations == [Violation("finite", "arm command has non-finite value(s): [1]=nan")]
    assert layer.respond(violations) is Action.ESTOP and layer.estop.active


def test_a_speed_violation_holds_without_latching_the_estop():
    layer = SafetyLayer()
    violations = layer.check_command(None, HOME, home_with(joint4=HOME[3] + 3.2 * DT), 0.05, DT, HOME_TCP)
    assert [v.rule for v in violations] == ["velocity"] and classify(violations) is Action.HOLD
    assert layer.respond(violations) is Action.HOLD and not layer.estop.active


def test_a_workspace_breach_latches_the_estop_until_it_is_released():
    layer = SafetyLayer()
    breach = layer.check_command(HOME, HOME, HOME, 0.05, DT, [0.25, 0.0, -0.01])
    assert layer.respond(breach) is Action.ESTOP
    assert layer.estop.reason == "workspace: tcp z -0.0100 m outside [0.0200, 0.5500] by more than 0.003 m"
    for _ in range(3):
        assert layer.respond(layer.check_command(*safe_command())) is Action.ESTOP
    layer.estop.release()
    assert layer.respond(layer.check_command(*safe_command())) is Action.SEND


def test_a_command_a_stop_carried_just_under_the_table_plane_is_sent_and_one_further_latches_the_estop():
    layer = SafetyLayer()  # workspace_tolerance_m 0.003
    assert layer.check_command(HOME, HOME, HOME, 0.05, DT, [0.25, 0.0, 0.0199]) == []
    beyond = layer.check_command(HOME, HOME, HOME, 0.05, DT, [0.25, 0.0, 0.0165])
    assert [v.rule for v in beyond] == ["workspace"] and layer.respond(beyond) is Action.ESTOP


def test_the_workspace_tolerance_is_for_commands_only_a_chunk_row_must_be_inside_the_box():
    assert check_workspace([0.25, 0.0, 0.0199], WorkspaceBox()) is not None


def test_stale_chunks_and_joint_states_hold_with_their_own_timeouts():
    layer = SafetyLayer()
    layer.chunk_watchdog.feed(10.0)
    layer.state_watchdog.feed(10.0)
    assert layer.check_streams(10.04) == []
    stale = layer.check_streams(10.1)
    assert stale == [Violation("joint_state_timeout", "no joint_state for 0.100 s (timeout 0.050 s)")]
    assert layer.respond(stale) is Action.HOLD
    assert [v.rule for v in layer.check_streams(10.6)] == ["action_chunk_timeout", "joint_state_timeout"]


def test_a_dry_run_layer_checks_everything_but_sends_no_command():
    layer = SafetyLayer(SafetyConfig(dry_run=True))
    assert layer.check_command(*safe_command()) == [] and not layer.sends_commands


def test_a_lagging_arm_passes_the_tracking_check():
    assert check_tracking(np.zeros(6), np.full(6, 0.05), 0.2) is None


def test_an_arm_far_from_its_command_fails_the_tracking_check_naming_the_joint():
    measured = np.zeros(6)
    measured[3] = 0.5
    violation = check_tracking(measured, np.zeros(6), 0.2)
    assert violation.rule == "tracking_error" and violation.detail.startswith("joint4 is 0.500 rad")


def test_a_joint_the_firmware_flags_at_a_limit_may_move_back_in_but_not_out():
    description = load_description()
    before = np.array(HOME_ARM_POSITIONS)
    middle = (description.arm[1].lower + description.arm[1].upper) / 2
    inwards, outwards = before.copy(), before.copy()
    inwards[1] += 0.001 * np.sign(middle - before[1])
    outwards[1] -= 0.001 * np.sign(middle - before[1])
    assert check_joint_limits(inwards, description, 0.02, before, flagged=(1,)) is None
    assert check_joint_limits(before, description, 0.02, before, flagged=(1,)) is None  # holding still
    violation = check_joint_limits(outwards, description, 0.02, before, flagged=(1,))
    assert violation is not None and "joint2 moves outwards" in violation.detail and "firmware" in violation.detail
    assert check_joint_limits(outwards, description, 0.02, before) is None  # unflagged, the same step is fine
