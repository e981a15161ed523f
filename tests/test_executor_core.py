"""The executor's cycle logic, driven by hand-made time (ROS-free)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla_policy.execution.chunks import Chunk
from ssm_vla_policy.execution.executor_core import ExecutorConfig, ExecutorCore, State
from ssm_vla_policy.execution.safety import SafetyConfig

DT = 0.005
HOME = np.array([*HOME_ARM_POSITIONS, 0.03])


class Loop:
    """An executor whose commands are followed perfectly by a pretend arm."""

    def __init__(self, config: ExecutorConfig | None = None):
        self.core = ExecutorCore(config)
        self.now = 0.0
        self.arm = HOME.copy()
        self.commands: list[np.ndarray] = []
        self.results = []

    def run(self, seconds: float, states: bool = True) -> None:
        for _ in range(round(seconds / DT)):
            if states:
                self.core.on_joint_state(self.now, self.arm)
            result = self.core.cycle(self.now)
            self.results.append(result)
            if result.command is not None:
                self.arm = result.command.copy()
                self.commands.append(result.command.copy())
            self.now += DT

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
    loop.arm = HOME + [0.05, 0, 0, 0, 0, 0, 0]  # the arm was pushed meanwhile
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
