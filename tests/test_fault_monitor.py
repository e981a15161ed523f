"""The fault runner's command-stream monitor and its scenario table, without a ROS graph."""

from __future__ import annotations

import numpy as np
import pytest
from ssm_vla_policy.execution.trajectory import MotionLimits, StreamingTrajectory
from ssm_vla_policy.faults.command_monitor import CommandMonitor
from ssm_vla_policy.faults.scenarios import FAULT_KINDS, SCENARIOS, Scenario, scenario

DT = 0.005
START = np.array([0.0, 1.0, -1.0, 0.0, 0.5, 0.0, 0.02])


def _ruckig_stream(targets, cycles=400):
    """Commands as the executor makes them: the streaming trajectory within the Piper's limits, one per period."""
    trajectory = StreamingTrajectory(MotionLimits.for_piper(), DT)
    trajectory.reset(START)
    trajectory.set_waypoints([0.3 * (i + 1) for i in range(len(targets))], np.array(targets))
    return [np.asarray(trajectory.step().position, dtype=float) for _ in range(cycles)]


def _feed(monitor, commands, t0=0.0, dt=DT):
    for i, q in enumerate(commands):
        monitor.add(t0 + i * dt, q)


def test_the_executors_own_trajectory_keeps_every_limit():
    monitor = CommandMonitor.for_piper()
    target = START + np.array([0.8, -0.4, 0.5, 0.3, -0.6, 0.9, 0.0])
    _feed(monitor, _ruckig_stream([target]))
    analysis = monitor.analyse()
    assert analysis.violations == []
    assert analysis.peak_ratio["velocity"] > 0.5  # it was a real move, near the limits


def test_a_step_beyond_full_speed_is_a_velocity_violation_of_that_joint():
    monitor = CommandMonitor.for_piper()
    commands = [START.copy() for _ in range(5)]
    jumped = START.copy()
    jumped[2] += 0.05  # 10 rad/s for one 5 ms period
    _feed(monitor, commands + [jumped] * 3)
    kinds = {(v.kind, v.joint) for v in monitor.analyse().violations}
    assert ("velocity", 2) in kinds


def test_a_jump_to_where_the_arm_is_measured_is_a_hold_not_a_violation():
    monitor = CommandMonitor.for_piper()
    moved = START + np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0])  # a sim reset put the arm here
    _feed(monitor, [START.copy()] * 5 + [moved] * 5)
    monitor.add_measured(5 * DT - 0.01, moved)
    analysis = monitor.analyse()
    assert analysis.violations == []
    assert analysis.holds_at_measured == 1


def test_a_command_after_a_gap_must_continue_from_where_the_stream_stopped():
    monitor = CommandMonitor.for_piper()
    far = START + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    _feed(monitor, [START.copy()] * 5)
    _feed(monitor, [far] * 3, t0=1.0)  # one second of silence, then a command 0.3 rad away
    assert [v.kind for v in monitor.analyse().violations] == ["jump_after_gap"]


def test_commands_past_a_joint_limit_and_non_finite_commands_are_violations():
    monitor = CommandMonitor.for_piper()
    past = START.copy()
    past[0] = monitor.description.arm[0].upper + 0.1
    nan = START.copy()
    nan[3] = np.nan
    monitor.add(0.0, past)
    monitor.add(DT, nan)
    kinds = sorted(v.kind for v in monitor.analyse().violations)
    assert kinds == ["non_finite", "position"]


def test_differences_below_the_drivers_resolution_are_not_judged():
    monitor = CommandMonitor.for_piper()
    settle = [START + np.array([0, 0, 0, 0, d, 0, 0]) for d in (0.0, 2e-6, 8e-6, 8e-6, 8e-6)]
    _feed(monitor, settle)
    assert monitor.analyse().violations == []


def test_a_hold_is_found_from_the_first_still_command_and_a_silent_stream_holds_at_once():
    monitor = CommandMonitor.for_piper()
    moving = [START + np.array([0.001 * i, 0, 0, 0, 0, 0, 0]) for i in range(40)]
    _feed(monitor, moving + [moving[-1]] * 60)
    assert monitor.held_from(0.0, 0.5) == pytest.approx(40 * DT)
    assert monitor.moving_at(0.1)
    silent = CommandMonitor.for_piper()
    _feed(silent, moving)
    assert silent.held_from(39 * DT, 1.0) == pytest.approx(39 * DT)
    assert silent.commands_between(0.5, 1.0) == 0


def test_every_scenario_names_a_known_fault_and_a_checkable_promise():
    names = [s.name for s in SCENARIOS]
    assert len(set(names)) == len(names)
    for s in SCENARIOS:
        assert s.fault in FAULT_KINDS
        e = s.expect
        assert e.hold_within_s or e.silent or e.rejected_chunks or e.episode_succeeds or e.moves_again_within_s
    assert {s.fault for s in SCENARIOS} == set(FAULT_KINDS)
    assert any(s.quick for s in SCENARIOS)


def test_a_scenario_with_an_unknown_fault_is_refused_by_name():
    from ssm_vla_policy.faults.scenarios import Expect

    with pytest.raises(ValueError, match="made_up"):
        Scenario("x", "made_up", "", Expect())
    with pytest.raises(KeyError, match="no fault scenario"):
        scenario("no_such_scenario")
