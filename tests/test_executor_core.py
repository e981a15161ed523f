"""The executor's cycle logic, driven by hand-made time (ROS-free)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from joint_limit_poses import delta_row_past_joint5_limit, on_joint5_limit

from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla_policy.execution.chunks import Chunk
from ssm_vla_policy.execution.executor_core import ExecutorConfig, ExecutorCore, State
from ssm_vla_policy.execution.firmware_status import ArmStatus
from ssm_vla_policy.execution.safety import SafetyConfig

DT = 0.005
HOME = np.array([*HOME_ARM_POSITIONS, 0.03])


class Loop:
    """An executor whose commands are followed perfectly by a pretend arm."""

    def __init__(self, config: ExecutorConfig | None = None, applies=lambda cycle: True):
        self.core = ExecutorCore(config)
        self.dt = self.core.period_s
        self.applies = applies  # which commands the driver passes on to the arm (all, or a slow driver's share)
        self.cycles = 0
        self.now = 0.0
        self.arm = HOME.copy()
        # The target the driver holds (its joint_ctrl): the last command it passed on. None: a driver without one.
        self.held: np.ndarray | None = HOME.copy()
        self.commands: list[np.ndarray] = []
        self.results = []

    def run(self, seconds: float, states: bool = True) -> None:
        for _ in range(round(seconds / self.dt)):
            if states:
                self.core.on_joint_state(self.now, self.arm)
                if self.held is not None:
                    self.core.on_driver_target(self.held)
            result = self.core.cycle(self.now)
            self.results.append(result)
            if result.command is not None:
                if self.applies(self.cycles):
                    self.arm = result.command.copy()
                    self.held = result.command.copy()
                self.commands.append(result.command.copy())
            self.cycles += 1
            self.now += self.dt

    def joint_chunk(self, offset, horizon=10, period=0.1, stamp=None) -> Chunk:
        rows = np.tile(self.arm, (horizon, 1))
        rows[:, 0] += np.linspace(offset / horizon, offset, horizon)
        return Chunk(self.now if stamp is None else stamp, "joint_absolute@1", horizon, 7, period, rows.ravel())


def test_nothing_is_sent_before_the_first_joint_state():
    loop = Loop()
    loop.run(0.1, states=False)
    assert loop.commands == [] and loop.results[-1].state == State.WAITING_FOR_STATE


def test_without_a_chunk_the_arm_holds_where_it_is():
    loop = Loop()
    loop.run(0.2)
    assert np.allclose(loop.commands[-1], HOME) and loop.results[-1].state == State.IDLE


def test_an_arm_pushed_past_a_joint_limit_is_held_at_the_limit():
    # Contact can push a joint past its limit (it happened in the sim): holding "where it is" would be a
    # command the driver refuses on every cycle, and the arm would never move again.
    loop = Loop()
    loop.arm[4] = 1.25  # joint5's limit is 1.22
    loop.run(0.1)
    upper = loop.core.description.arm[4].upper
    assert all(c[4] <= upper + 1e-12 for c in loop.commands)
    assert loop.commands[-1][4] == pytest.approx(upper) and loop.results[-1].state in (State.IDLE, State.HOLDING)


def test_the_arm_goes_home_from_the_power_on_rest_pose():
    # A Piper parks with every joint near 0 rad: ON joint2's (0..3.14) and joint3's (-2.967..0) limits, and
    # the encoders may read a hair past them.
    loop = Loop()
    loop.arm[:6] = [0.0, -0.0004, 0.0003, 0.0, 0.0, 0.0]
    loop.run(0.1)
    assert np.allclose(loop.commands[-1][:6], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # held where it rests, at the limits
    loop.core.go_home(loop.now)
    loop.run(5.0)
    assert np.allclose(loop.commands[-1][:6], HOME[:6], atol=1e-6)
    assert all(not r.violations for r in loop.results)


def test_a_chunk_is_tracked_within_the_limits():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))  # one chunk covers the whole move
    loop.run(0.05)
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.3)) is None
    loop.run(1.5)
    assert loop.commands[-1][0] == pytest.approx(HOME[0] + 0.3, abs=0.01)
    velocity = np.diff(np.array(loop.commands)[:, :6], axis=0) / DT
    assert np.abs(velocity).max() <= 3.0 + 1e-6
    assert all(not r.violations for r in loop.results)


def test_a_bad_chunk_is_refused_and_changes_nothing():
    loop = Loop()
    loop.run(0.05)
    bad = loop.joint_chunk(0.3)
    bad = dataclasses.replace(bad, actions=np.where(np.arange(bad.actions.size) == 3, np.nan, bad.actions))
    assert "NaN/Inf" in loop.core.on_chunk(loop.now, bad)
    loop.run(0.2)
    assert np.allclose(loop.commands[-1], HOME) and loop.core.counters.chunks_rejected == 1


def test_when_chunks_stop_coming_the_arm_decelerates_and_holds():
    config = ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=0.3))
    loop = Loop(config)
    loop.run(0.05)
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(1.0, horizon=20)) is None  # a long move, then silence
    loop.run(2.0)
    assert loop.results[-1].state == State.HOLDING
    positions = np.array(loop.commands)[:, 0]
    velocity = np.diff(positions) / DT
    acceleration = np.diff(velocity) / DT
    assert abs(velocity[-1]) < 1e-6  # at rest
    assert np.abs(acceleration).max() <= 5.0 + 1e-3  # decelerated within the firmware limit
    assert positions[-1] < HOME[0] + 1.0  # it stopped before the (stale) chunk's end


def test_stale_joint_states_stop_all_commands_and_recovery_starts_from_the_measured_state():
    loop = Loop()
    loop.run(0.1)
    count = len(loop.commands)
    loop.run(0.3, states=False)
    assert len(loop.commands) <= count + 10  # at most state_timeout_s worth of cycles, then nothing
    assert loop.results[-1].state == State.NO_STATE and loop.results[-1].command is None
    loop.arm = HOME + [0.1, 0, 0, 0, 0, 0, 0]  # the arm was pushed meanwhile
    loop.run(0.1)
    assert np.allclose(loop.commands[-1], loop.arm)


def test_joint_states_with_nan_count_as_no_state_and_stop_all_commands():
    loop = Loop()
    loop.run(0.1)
    count = len(loop.commands)
    for _ in range(round(0.3 / DT)):
        loop.core.on_joint_state(loop.now, np.where(np.arange(7) == 2, np.nan, loop.arm))
        result = loop.core.cycle(loop.now)
        loop.commands += [] if result.command is None else [result.command]
        loop.now += DT
    assert len(loop.commands) <= count + 10  # as with no states at all: then nothing
    assert result.state == State.NO_STATE and result.command is None


def test_the_estop_latches_until_released():
    loop = Loop()
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.5))
    loop.run(0.2)
    loop.core.estop("operator pressed stop")
    loop.run(1.0)
    assert loop.results[-1].state == State.ESTOP
    assert abs(loop.commands[-1][0] - loop.commands[-2][0]) < 1e-9  # stopped
    assert "e-stop active" in loop.core.on_chunk(loop.now, loop.joint_chunk(0.1))
    loop.core.release_estop()
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.1)) is None


def test_dry_run_computes_but_sends_nothing():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(dry_run=True)))
    loop.run(0.05)
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.3)) is None
    loop.run(0.2)
    assert loop.commands == [] and loop.results[-1].state == State.TRACKING


def test_go_home_returns_to_the_home_posture():
    loop = Loop()
    loop.arm = HOME + [0.3, -0.1, 0.1, 0, 0, 0, 0]
    loop.run(0.05)
    loop.core.go_home(loop.now)
    loop.run(5.0)
    assert loop.commands[-1][:6] == pytest.approx(HOME[:6], abs=1e-3)
    assert loop.results[-1].state == State.IDLE


def test_opening_the_gripper_fully_never_trips_its_limit():
    # A 10 Hz policy ramping the opening into the end stop: Ruckig passes the waypoints with velocity.
    loop = Loop()
    loop.run(0.05)
    start = loop.now
    for _ in range(15):
        times = loop.now - start + 0.1 * np.arange(1, 11)
        rows = np.tile(loop.arm, (10, 1))
        rows[:, 6] = np.minimum(0.03 + 0.12 * times, 0.07)
        loop.core.on_chunk(loop.now, Chunk(loop.now, "joint_absolute@1", 10, 7, 0.1, rows.ravel()))
        loop.run(0.1)
    assert not [r.violations for r in loop.results if r.violations]
    assert max(c[6] for c in loop.commands) <= loop.core.description.gripper_max_opening
    assert loop.commands[-1][6] == pytest.approx(0.07, abs=1e-4)


def test_an_arm_moved_by_something_else_is_held_where_it_now_is():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.3))
    loop.run(0.3)
    loop.arm = np.array([*HOME_ARM_POSITIONS, 0.05])  # teleported home (a sim reset; a push by hand)
    loop.arm[0] += 0.5
    loop.run(0.005)
    result = loop.results[-1]
    assert [v.rule for v in result.violations] == ["tracking_error"] and "joint1" in result.reason
    assert result.state == State.HOLDING
    np.testing.assert_allclose(result.command, loop.arm)  # the new place, not the old plan
    loop.run(0.2)
    np.testing.assert_allclose(loop.commands[-1], loop.arm, atol=1e-9)


def test_ordinary_tracking_lag_is_not_a_tracking_error():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(1.0))
    lagging = []
    for _ in range(200):  # the pretend arm runs three cycles behind the commands
        loop.core.on_joint_state(loop.now, (loop.commands[-4] if len(loop.commands) > 4 else HOME))
        result = loop.core.cycle(loop.now)
        lagging.append(result)
        loop.commands.append(result.command.copy())
        loop.now += DT
    assert not [r.violations for r in lagging if r.violations]


def test_commands_at_a_slower_rate_track_the_chunk_within_the_limits():
    loop = Loop(ExecutorConfig(command_period_s=1 / 110, safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.3)) is None
    loop.run(1.5)
    assert loop.commands[-1][0] == pytest.approx(HOME[0] + 0.3, abs=0.01)
    velocity = np.diff(np.array(loop.commands)[:, :6], axis=0) / loop.dt
    assert np.abs(velocity).max() <= 3.0 + 1e-6
    assert all(not r.violations for r in loop.results)


def test_a_command_rate_too_slow_for_the_jump_backstop_is_refused_by_name():
    with pytest.raises(ValueError, match="max_step_rad"):
        ExecutorCore(ExecutorConfig(command_period_s=0.02))  # 3 rad/s x 20 ms = 0.06 rad > 0.05


def test_a_driver_that_passes_on_only_part_of_the_commands_still_tracks_safely():
    # AgileX's driver at INFO log level applies about 55 % of a 200 Hz stream: the arm then follows the
    # commands it got, a cycle or two late, and no rule may mistake that for a fault.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)), applies=lambda k: (k * 11) % 20 < 11)
    loop.run(0.05)
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.3)) is None
    loop.run(1.5)
    assert loop.arm[0] == pytest.approx(HOME[0] + 0.3, abs=0.01)
    assert loop.core.counters.by_rule == {} and all(not r.violations for r in loop.results)
    velocity = np.diff(np.array(loop.commands)[:, :6], axis=0) / DT  # what was sent kept every limit
    assert np.abs(velocity).max() <= 3.0 + 1e-6


def test_a_firmware_collision_latches_the_estop_until_released():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.5))
    loop.run(0.2)
    loop.core.on_arm_status(ArmStatus(arm_status=0x07))
    loop.run(1.0)
    assert loop.results[-1].state == State.ESTOP and "collision detected" in loop.results[-1].reason
    assert abs(loop.commands[-1][0] - loop.commands[-2][0]) < 1e-9  # stopped
    loop.core.on_arm_status(ArmStatus())  # the firmware recovered: the e-stop stays latched
    assert "e-stop active" in loop.core.on_chunk(loop.now, loop.joint_chunk(0.1))
    loop.core.release_estop()
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.1)) is None


def test_a_firmware_hold_stops_the_arm_refuses_chunks_and_lifts_when_it_clears():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.5))
    loop.run(0.2)
    loop.core.on_arm_status(ArmStatus(ctrl_mode=0x02))  # someone switched the arm to teach mode
    loop.run(1.0)
    assert loop.results[-1].state == State.HOLDING and "teach" in loop.results[-1].reason
    assert abs(loop.commands[-1][0] - loop.commands[-2][0]) < 1e-9
    assert "firmware" in loop.core.on_chunk(loop.now, loop.joint_chunk(0.1))
    loop.core.on_arm_status(ArmStatus())
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.1)) is None
    loop.run(0.2)
    assert loop.results[-1].state == State.TRACKING


def test_a_joint_the_firmware_flags_at_its_limit_is_not_driven_further_out():
    # joint2 at home (1.5 rad) lies below the middle of its range (0..3.14): down is out, up is in.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_arm_status(ArmStatus(angle_limit=(False, True, False, False, False, False)))

    def joint2_chunk(offset):
        rows = np.tile(loop.arm, (10, 1))
        rows[:, 1] += np.linspace(offset / 10, offset, 10)
        return Chunk(loop.now, "joint_absolute@1", 10, 7, 0.1, rows.ravel())

    loop.core.on_chunk(loop.now, joint2_chunk(-0.2))
    loop.run(0.3)
    assert loop.results[-1].state == State.HOLDING
    assert any("firmware flags it" in r.reason for r in loop.results)
    assert abs(loop.arm[1] - HOME[1]) < 0.01
    loop.core.on_chunk(loop.now, joint2_chunk(0.05))  # back towards the middle: allowed
    loop.run(1.5)
    assert loop.arm[1] == pytest.approx(HOME[1] + 0.05, abs=0.005)


def test_a_chunk_computed_before_the_arm_was_moved_by_something_else_is_refused():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    observed = loop.now - loop.dt  # the last state before the push
    loop.arm = loop.arm + [0.5, 0, 0, 0, 0, 0, 0]  # pushed (a hand, a sim reset)
    loop.run(0.05)
    reason = loop.core.on_chunk(loop.now, loop.joint_chunk(0.1, stamp=observed))
    assert reason is not None and "before the executor started again" in reason
    assert loop.core.on_chunk(loop.now, loop.joint_chunk(0.1)) is None  # one from after the push is fine


def test_a_chunk_with_nan_is_refused_for_its_nan_even_when_it_is_also_from_before_a_restart():
    # The refusal names the sender's bug, not the timing it happened to have as well (the faults run's chunk_nan
    # copies the policy's newest chunk, whose stamp a restart on a busy machine can make old).
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    observed = loop.now - loop.dt
    loop.arm = loop.arm + [0.5, 0, 0, 0, 0, 0, 0]
    loop.run(0.05)
    bad = loop.joint_chunk(0.1, stamp=observed)
    bad = dataclasses.replace(bad, actions=np.where(np.arange(bad.actions.size) % 3 == 0, np.nan, bad.actions))
    assert "NaN/Inf" in loop.core.on_chunk(loop.now, bad)


def test_a_gap_in_joint_states_restarts_from_the_measured_arm_and_drops_the_plan():
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.5))
    loop.run(0.1)
    loop.now += 0.3  # no states for 0.3 s (the sim settles a new episode, a driver stalls)
    moved = loop.arm.copy()
    loop.run(0.2)
    assert loop.results[-1].state == State.IDLE  # the old chunk is gone
    np.testing.assert_allclose(loop.commands[-1], moved, atol=1e-9)


def test_states_that_arrive_late_in_a_burst_with_no_gap_in_their_stamps_do_not_stop_a_moving_arm():
    # The executor's callbacks were held up (a busy machine): the driver's states come in late, none missing. The
    # plan goes on; stopping a moving arm in one command would ask for far more than its acceleration limit.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0, state_timeout_s=0.5)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(0.5))
    loop.run(0.2)
    stamp = loop.now - loop.dt
    late = loop.now + 0.08  # 80 ms after the last one: over the 50 ms a gap takes, under the watchdog here
    for _ in range(16):  # the states of those 80 ms, each 5 ms after the one before
        stamp += loop.dt
        loop.core.on_joint_state(late, loop.arm, measured_at_s=stamp)
    loop.now = late
    loop.run(0.05)
    assert loop.results[-1].state == State.TRACKING
    steps = np.abs(np.diff(np.array(loop.commands[-20:])[:, 0]))
    assert np.all(np.abs(np.diff(steps)) <= 5.0 * loop.dt**2 * 1.05)  # no stop in one command


def test_a_gap_in_the_drivers_stamps_while_commands_go_on_stops_the_arm_within_its_limits():
    # The driver's stamps skip 40 ticks (it stalled) while the executor kept streaming and the arm followed:
    # the plan from before the gap is void, and the arm decelerates from the stream's own motion.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(1.0))
    loop.run(0.3)
    assert loop.results[-1].state == State.TRACKING
    stamp = loop.now
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=stamp)
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=stamp + 0.2)  # 40 ticks missing
    loop.run(0.01)
    old = loop.joint_chunk(0.5, stamp=stamp - 0.05)  # from an observation before the gap
    assert "before the executor started again" in loop.core.on_chunk(loop.now, old)
    loop.run(1.5)  # a jerk-limited stop from full acceleration takes about a second
    assert [r.state for r in loop.results[-302:]] == [State.HOLDING] * 302
    positions = np.array(loop.commands)[:, 0]
    acceleration = np.diff(positions, 2) / DT**2
    assert np.abs(acceleration).max() <= 5.0 + 1e-3  # no stop in one command
    assert np.ptp(positions[-20:]) < 1e-6  # and then still


def test_a_restart_where_the_arm_still_is_at_its_last_command_keeps_the_gripper_closed_on_its_object():
    # A closed gripper on a 2 cm object measures 2 cm: resuming from the measurement would open the grip.
    loop = Loop()
    loop.run(0.1)
    commanded = loop.commands[-1].copy()
    loop.run(0.3, states=False)  # joint states stop: nothing is sent
    assert loop.results[-1].state == State.NO_STATE
    loop.arm = commanded.copy()
    loop.arm[6] = commanded[6] + 0.02
    loop.run(0.1)
    np.testing.assert_allclose(loop.commands[-1], commanded, atol=1e-9)


def test_a_new_executor_starts_from_the_target_the_driver_holds_and_keeps_a_grip_it_never_commanded():
    # The executor process was restarted while the gripper held a 2 cm block: the driver still holds "closed".
    loop = Loop()
    loop.held = HOME.copy()
    loop.held[6] = 0.0
    loop.arm[6] = 0.02
    loop.run(0.1)
    assert loop.commands and all(c[6] == 0.0 for c in loop.commands)
    np.testing.assert_allclose(loop.commands[0][:6], HOME[:6], atol=1e-9)
    assert loop.core.started_from == "the driver's held target"


def test_a_new_executor_without_the_drivers_target_waits_for_it_then_starts_from_the_measured_arm():
    loop = Loop()
    loop.held = None
    loop.arm[6] = 0.02
    loop.run(0.5)
    assert loop.commands == []
    assert loop.results[-1].state == State.WAITING_FOR_STATE and "driver's held target" in loop.results[-1].reason
    loop.run(0.05)
    np.testing.assert_allclose(loop.commands[0], loop.arm, atol=1e-9)


def test_a_driver_target_away_from_where_the_arm_is_is_not_where_a_new_executor_starts():
    # 0.3 rad off: something else moved the arm (or the read-back is old); the start is never a drive
    loop = Loop()
    loop.held = HOME.copy()
    loop.held[0] += 0.3
    loop.held[6] = 0.0
    loop.arm[6] = 0.02
    loop.run(0.05)
    np.testing.assert_allclose(loop.commands[0], loop.arm, atol=1e-9)
    assert loop.core.started_from == "the measured arm"


def test_a_driver_target_with_nan_or_outside_the_arm_is_ignored_with_a_reason():
    core = ExecutorCore()
    bad = HOME.copy()
    bad[2] = np.nan
    assert "NaN/Inf" in core.on_driver_target(bad)
    far = HOME.copy()
    far[0] = 40.0
    assert "driver target position of joint1" in core.on_driver_target(far)
    assert core.on_driver_target(HOME[:6]) is not None


def test_a_restart_after_the_arm_jumped_holds_where_it_now_is_and_never_drives_it_back():
    # A sim reset mid-motion: the driver's stamps jump (the settling) and the arm is somewhere else.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(1.0))
    loop.run(0.3)
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=loop.now)
    loop.arm = np.array([*HOME_ARM_POSITIONS, 0.07])
    loop.arm[1] += 0.1  # 0.1 rad: under the tracking-error hold, over what tracking lag explains
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=loop.now + 0.25)
    loop.run(0.2)
    np.testing.assert_allclose(loop.commands[-1], loop.arm, atol=1e-9)
    assert loop.results[-1].state == State.IDLE


def test_a_moment_without_joint_states_while_moving_stops_the_arm_within_its_limits_not_in_one_command():
    # States 60 ms late (a busy machine): the watchdog trips and a cycle or two send nothing; the arm is still
    # where the stream left it, so it decelerates from the stream's motion.
    loop = Loop(ExecutorConfig(safety=SafetyConfig(chunk_timeout_s=2.0)))
    loop.run(0.05)
    loop.core.on_chunk(loop.now, loop.joint_chunk(1.0))
    loop.run(0.3)
    loop.run(0.06, states=False)
    assert any(r.state == State.NO_STATE for r in loop.results[-3:])
    loop.run(1.5)
    positions = np.array(loop.commands)[:, 0]
    assert np.abs(np.diff(positions, 2) / DT**2).max() <= 5.0 + 1e-3
    assert loop.results[-1].state == State.HOLDING and np.ptp(positions[-20:]) < 1e-6


def test_after_a_jump_in_the_drivers_stamps_a_restart_takes_the_measured_gripper_not_the_last_command():
    # a sim reset that left the arm where it was but opened the gripper: the new episode starts open
    loop = Loop()
    loop.run(0.1)
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=loop.now)
    loop.arm = loop.commands[-1].copy()
    loop.arm[6] = 0.07
    loop.core.on_joint_state(loop.now, loop.arm, measured_at_s=loop.now + 0.3)
    loop.run(0.05)
    assert loop.commands[-1][6] == pytest.approx(0.07)



def test_a_chunk_row_a_hair_past_a_joint_limit_is_followed_at_the_nearest_pose_and_counted():
    loop = Loop()
    loop.arm[:6] = on_joint5_limit(loop.core.kinematics)
    loop.run(0.1)
    row = delta_row_past_joint5_limit(loop.core.kinematics, 0.005)  # about 1 mm and 0.3 deg out of reach
    assert loop.core.on_chunk(loop.now, Chunk(loop.now, "ee_delta@1", 1, 7, 0.1, row.ravel())) is None
    assert loop.core.counters.rows_at_nearest_pose == 1
    loop.run(0.3)
    assert np.all(np.array(loop.commands)[:, 4] <= loop.core.kinematics.upper[4])
    exact = ExecutorCore(dataclasses.replace(ExecutorConfig(), ik_reach_position_m=0.0, ik_reach_rotation_rad=0.0))
    exact.on_joint_state(0.0, loop.arm)
    assert "no IK solution" in exact.on_chunk(0.0, Chunk(0.0, "ee_delta@1", 1, 7, 0.1, row.ravel()))
