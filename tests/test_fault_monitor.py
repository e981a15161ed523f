"""The fault runner's command-stream monitor and its scenario table, without a ROS graph."""

from __future__ import annotations

import numpy as np
import pytest
from ssm_vla_policy.execution.trajectory import MotionLimits, StreamingTrajectory
from ssm_vla_policy.faults.command_monitor import CommandMonitor, unseen_commands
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


def test_the_state_gap_of_a_fault_is_found_by_the_drivers_stamps_however_late_they_arrived():
    monitor = CommandMonitor.for_piper()
    stamps = [round(10.0 + i * DT, 3) for i in range(200)]
    stamps = stamps[:80] + stamps[180:]  # 0.5 s of states never reached the stack
    for i, stamp in enumerate(stamps):  # all received in one late burst, at once
        monitor.add_measured(30.0 + i * 1e-5, START, stamp)
    assert monitor.state_gap(30.0, 30.5) == pytest.approx((10.395, 10.9))


def test_the_commands_stamped_within_a_span_are_counted_by_their_stamps_not_their_arrival():
    monitor = CommandMonitor.for_piper()
    for i in range(10):
        monitor.add(50.0, START, stamp_s=1.0 + 0.1 * i)  # all arrived at once, long after
    assert monitor.commands_stamped(1.25, 1.65) == pytest.approx([1.3, 1.4, 1.5, 1.6])


def test_a_jump_to_the_measured_arm_is_matched_by_stamps_when_this_process_got_the_measurement_late():
    monitor = CommandMonitor.for_piper()
    moved = START + np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0])
    for i in range(10):
        monitor.add(1.0 + i * DT, START if i < 5 else moved, stamp_s=20.0 + i * DT)
    monitor.add_measured(1.6, moved, stamp_s=20.02)  # arrived 0.6 s late, measured as the jump was commanded
    analysis = monitor.analyse()
    assert analysis.violations == [] and analysis.holds_at_measured == 1


def test_commands_the_monitor_never_received_are_not_read_as_one_long_step():
    # a steady 1 rad/s on joint1 (0.005 rad a command); commands 5 and 6 never reached the monitor
    commands = [START + np.array([0.005 * i, 0, 0, 0, 0, 0, 0]) for i in range(12)]
    kept = [q for i, q in enumerate(commands) if i not in (5, 6)]
    told = CommandMonitor.for_piper()
    for i, q in enumerate(kept):
        told.add(i * DT, q, lost_before=2 if i == 5 else 0)
    analysis = told.analyse()
    assert analysis.violations == [] and analysis.commands_lost == 2
    untold = CommandMonitor.for_piper()
    _feed(untold, kept)
    assert untold.analyse().violations  # the same stream, the loss unknown: a step three times as long


@pytest.mark.parametrize(("sequence", "last", "expected"), [
    (8, 7, (0, 0)),  # the next one
    (10, 7, (2, 0)),  # two lost in between
    (1, 900, (0, 0)),  # a new executor process, seen from its first command
    (380, 900, (0, 379)),  # a new process whose first 379 went out before this subscription matched it
    (5, 0, (0, 4)),  # the first command of the run, seen late
    (0, 12, (0, 0)),  # the middleware gives no numbers
])
def test_the_publisher_s_numbers_tell_lost_commands_from_a_new_executor_seen_late(sequence, last, expected):
    assert unseen_commands(sequence, last) == expected


def test_a_new_executor_seen_late_is_not_judged_against_the_old_one_s_last_command():
    # the old executor stopped at START; the new one is first seen 2 s later, moving, far from there and from
    # every measurement (the arm is grasping: the gripper's opening differs)
    moving = [START + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.15 + 0.01 * i, -0.02]) for i in range(6)]
    for unseen, judged in ((379, False), (0, True)):
        monitor = CommandMonitor.for_piper()
        _feed(monitor, [START.copy()] * 5)
        for i, q in enumerate(moving):
            monitor.add(2.0 + i * DT, q, unseen_at_start=unseen if i == 0 else 0)
        analysis = monitor.analyse()
        kinds = [v.kind for v in analysis.violations]
        if judged:
            assert kinds == ["jump_after_gap"]
        else:
            assert kinds == [] and analysis.commands_unseen_at_start == 379 and analysis.late_starts == 1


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


# -- the recorder scenarios' judge: the bag against the fault's time ---------------------------------------
def _recorded_run(tmp_path, fault_clock_s: float):
    from ssm_vla_policy.faults.runner import FaultRun
    from synthetic_bags import Recipe, write_episode

    bag = write_episode(tmp_path / "ep", Recipe(steps=20, start_s=100.0))  # messages up to t = 102.0 s
    return FaultRun(bag=str(bag), injected_clock_s=fault_clock_s)


def test_a_bag_reading_back_to_within_the_flush_period_before_the_fault_is_judged_readable(tmp_path):
    from ssm_vla_policy.faults.runner import judge_bag

    checks, notes, figures = {}, [], {}
    judge_bag(_recorded_run(tmp_path, 102.5), 1.5, checks, notes, figures)
    assert checks == {"bag_readable": True}
    assert figures["bag"]["readable_to_s_before_fault"] == pytest.approx(0.505, abs=0.01)
    assert notes[0].startswith("the bag (complete) reads back to +0.50 s before the fault (bound 1.5 s)")


def test_a_bag_ending_long_before_the_fault_is_not_readable_up_to_it(tmp_path):
    from ssm_vla_policy.faults.runner import judge_bag

    checks, notes, figures = {}, [], {}
    judge_bag(_recorded_run(tmp_path, 110.0), 1.5, checks, notes, figures)
    assert checks == {"bag_readable": False}


def test_a_bag_that_does_not_open_fails_the_check_with_the_bags_own_error(tmp_path):
    from ssm_vla_policy.faults.runner import judge_bag, FaultRun

    checks, notes = {}, []
    judge_bag(FaultRun(bag=str(tmp_path / "missing"), injected_clock_s=1.0), 1.5, checks, notes, {})
    assert checks == {"bag_readable": False}
    assert notes == [f"the bag does not read back: {tmp_path / 'missing'}: does not exist"]


def test_the_soak_leaves_the_recorder_faults_to_the_scenario_runs():
    from ssm_vla_policy.faults.soak import soak_scenarios

    assert not any(s.records for s in soak_scenarios())
    assert {s.fault for s in SCENARIOS if s.records} == {"kill_recorder", "recorder_disk_full"}


def test_the_time_to_stop_grows_with_the_speed_the_stream_had_and_is_nothing_for_a_still_one():
    monitor = CommandMonitor.for_piper()
    still = [START.copy() for _ in range(40)]
    slow = [START + [0.2 * DT * i, 0, 0, 0, 0, 0, 0] for i in range(40)]  # 0.2 rad/s on joint1
    fast = [START + [1.0 * DT * i, 0, 0, 0, 0, 0, 0] for i in range(40)]
    times = []
    for t0, stream in ((0.0, still), (1.0, slow), (2.0, fast)):
        _feed(monitor, stream, t0)
        times.append(monitor.stopping_time_s(t0, t0 + 0.19))
    a, j = monitor.limits.max_acceleration[0], monitor.limits.max_jerk[0]
    assert times[0] == 0.0
    assert times[1] == pytest.approx(0.2 / a + 2 * a / j)
    assert times[2] == pytest.approx(1.0 / a + 2 * a / j)


def test_a_task_lost_to_a_starved_graph_is_inconclusive_not_a_pass_or_a_fail():
    from ssm_vla_policy.faults.runner import FaultRun, judge

    run = FaultRun(episode_started_at=0.0, injected_at=1.0, cleared_at=1.0, ended_at=5.0, rejected_after=12,
                   stale_before=2, stale_after=9)
    result = judge(scenario("chunk_nan"), run, CommandMonitor.for_piper())
    assert result.verdict == "INCONCLUSIVE" and not result.passed
    assert "tripped 7 time(s) without a joint-state fault" in result.inconclusive
    assert "task_done" not in result.checks and all(result.checks.values())
    run.stale_after = run.stale_before  # no starvation: the lost task is the fault's
    assert judge(scenario("chunk_nan"), run, CommandMonitor.for_piper()).verdict == "FAIL"
    run.rejected_after = 0  # a judged check failed: a fail, whatever else could not be judged
    run.stale_after = 9
    assert judge(scenario("chunk_nan"), run, CommandMonitor.for_piper()).verdict == "FAIL"


def _states_with_a_gap(monitor, last_good_s: float, first_good_s: float, received_s: float) -> None:
    """The driver's states, stamped every 5 ms from 9.5 s to 11 s with none in (last_good_s, first_good_s), as the
    runner's process received them: all late, from received_s on."""
    stamps = [s for s in np.arange(9.5, 11.0, DT) if not last_good_s + 1e-9 < s < first_good_s - 1e-9]
    for i, stamp in enumerate(stamps):
        monitor.add_measured(received_s + i * 1e-4, START, float(stamp))


def test_a_silent_hold_is_timed_on_the_graphs_clock_from_the_last_good_state_to_the_last_command():
    from ssm_vla_policy.faults.runner import FaultRun, judge

    monitor = CommandMonitor.for_piper()
    for i in range(100):  # commands arrive late (a busy machine), stamped 10.0 + 5 ms each, the last at 10.06 s
        if 10.0 + i * DT <= 10.06 + 1e-9:
            monitor.add(1.0 + i * DT + 0.08, START, stamp_s=10.0 + i * DT)
    _states_with_a_gap(monitor, 10.0, 10.5, received_s=1.5)  # no state from 10.0 s to 10.5 s
    run = FaultRun(episode_started_at=0.0, injected_at=1.0, cleared_at=1.6, ended_at=3.0)
    result = judge(scenario("joint_states_stop"), run, monitor)
    assert result.figures["silent_after_last_state_s"] == pytest.approx(0.06)
    assert result.checks["held_in_time"]
    assert result.checks["silent_during_fault"]  # delivered up to 0.14 s late, but stamped in time


def test_commands_stamped_well_after_the_last_good_state_are_commands_during_the_fault():
    from ssm_vla_policy.faults.runner import FaultRun, judge

    monitor = CommandMonitor.for_piper()
    for i in range(13):  # the executor went on 0.26 s after the last state it got (9.8 s)
        monitor.add(1.0 + i * DT, START, stamp_s=9.8 + i * 0.02)
    _states_with_a_gap(monitor, 9.8, 10.5, received_s=1.5)
    late = judge(scenario("joint_states_stop"), FaultRun(episode_started_at=0.0, injected_at=1.0, cleared_at=1.6,
                                                         ended_at=3.0), monitor)
    assert not late.checks["held_in_time"] and not late.checks["silent_during_fault"]


def test_what_the_monitor_saw_is_saved_for_a_look_afterwards(tmp_path):
    monitor = CommandMonitor.for_piper()
    _feed(monitor, [START] * 3)
    monitor.add_measured(0.0, START, stamp_s=4.0)
    monitor.save(tmp_path / "stream.npz")
    saved = np.load(tmp_path / "stream.npz")
    assert saved["commands"].shape == (3, 7) and saved["measured_stamps"].tolist() == [4.0]
