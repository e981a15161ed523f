"""Action chunks to jerk-limited joint commands: the Piper's limits, streaming with Ruckig, chunk aggregation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ssm_vla.robot.description import (
    FIRMWARE_MAX_JOINT_ACCELERATION,
    FIRMWARE_MAX_JOINT_SPEED,
    HOME_ARM_POSITIONS,
    load_description,
)
from ssm_vla_policy.execution.aggregation import AGGREGATION_MODES, ChunkAggregator
from ssm_vla_policy.execution.trajectory import (
    CONTROL_PERIOD_S,
    DOFS,
    GRIPPER_MAX_VELOCITY,
    MotionLimits,
    StreamingTrajectory,
    TrajectoryError,
)

DT = CONTROL_PERIOD_S
LIMITS = MotionLimits.for_piper()
HOME = np.array([*HOME_ARM_POSITIONS, 0.035])  # gripper half open
# A smooth chunk well inside the limits: 0.5 Hz, peak 0.94 rad/s, 3 rad/s^2, 9.3 rad/s^3 on the arm.
AMPLITUDE = np.array([0.3, 0.2, 0.25, 0.3, 0.2, 0.3, 0.02])
OMEGA = 2 * np.pi * 0.5
ROW_PERIOD_S = 0.02  # the policy's 50 Hz rows
# Float round-off on top of Ruckig's exact limits.
TOLERANCE = 1e-9


def sinusoid(t, offset=0.0, phase=0.0) -> np.ndarray:
    return HOME + offset + AMPLITUDE * np.sin(OMEGA * np.asarray(t, float)[..., None] + phase)


def sinusoid_velocity(t, phase=0.0) -> np.ndarray:
    return AMPLITUDE * OMEGA * np.cos(OMEGA * np.asarray(t, float)[..., None] + phase)


@dataclass
class Run:
    """What a trajectory commanded over some cycles, with the state it started from as row 0."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    time_s: np.ndarray
    finished: np.ndarray

    def __add__(self, later: Run) -> Run:
        return Run(*(np.concatenate([a, b[1:]]) for a, b in zip(self.fields(), later.fields())))

    def fields(self):
        return self.position, self.velocity, self.acceleration, self.time_s, self.finished

    @property
    def jerk(self) -> np.ndarray:
        return np.diff(self.acceleration, axis=0) / DT


def run(trajectory: StreamingTrajectory, cycles: int) -> Run:
    rows = [(trajectory.position, trajectory.velocity, trajectory.acceleration, 0.0, False)]
    for _ in range(cycles):
        s = trajectory.step()
        rows.append((s.position, s.velocity, s.acceleration, s.time_s, s.finished))
    return Run(*(np.array(column) for column in zip(*rows)))


def assert_within_limits(motion: Run, limits: MotionLimits = LIMITS) -> None:
    assert np.all(np.abs(motion.velocity) <= limits.max_velocity + TOLERANCE)
    assert np.all(np.abs(motion.acceleration) <= limits.max_acceleration + TOLERANCE)
    assert np.all(np.abs(motion.jerk) <= limits.max_jerk * (1 + 1e-6))


def tracking_sinusoid(seconds: float) -> StreamingTrajectory:
    """A trajectory on the sinusoid's state at t=0, following its waypoints for `seconds`."""
    trajectory = StreamingTrajectory()
    trajectory.reset(sinusoid(0.0), sinusoid_velocity(0.0))
    times = np.arange(0.0, seconds + 1e-9, ROW_PERIOD_S)
    trajectory.set_waypoints(times, sinusoid(times))
    return trajectory


def tracking_waypoints(now_s: float, seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The sinusoid's waypoints from `now_s` on, at times relative to now."""
    times = np.arange(0.0, seconds + 1e-9, ROW_PERIOD_S)
    return times, sinusoid(now_s + times)


# The opposite phase, up to 1.2 rad away: the arm must turn round and run to rejoin it.
FAR_OFFSET = np.array([1.0, -0.8, 0.8, 1.0, -0.6, 1.0, 0.03])


def switch_to_a_far_chunk(trajectory: StreamingTrajectory, now_s: float, seconds: float = 3.0) -> None:
    times = np.arange(0.0, seconds + 1e-9, ROW_PERIOD_S)
    trajectory.set_waypoints(times, sinusoid(now_s + times, FAR_OFFSET, np.pi))


# -- limits


def test_limits_come_from_the_description_capped_by_the_firmware():
    description = load_description()
    assert description.arm_limits("joint1").velocity > FIRMWARE_MAX_JOINT_SPEED  # the URDF's 3.142
    assert LIMITS.max_velocity[0] == 3.0
    expected = [min(j.velocity, FIRMWARE_MAX_JOINT_SPEED) for j in description.arm]
    np.testing.assert_array_equal(LIMITS.max_velocity[:6], expected)
    np.testing.assert_array_equal(LIMITS.max_acceleration[:6], FIRMWARE_MAX_JOINT_ACCELERATION)
    assert LIMITS.max_acceleration[0] == 5.0
    assert LIMITS.max_velocity[6] == GRIPPER_MAX_VELOCITY


def test_scales_slow_the_arm_and_leave_the_gripper_alone():
    slow = MotionLimits.for_piper(velocity_scale=0.5, acceleration_scale=0.2, jerk=10.0)
    np.testing.assert_allclose(slow.max_velocity, [1.5] * 6 + [GRIPPER_MAX_VELOCITY])
    np.testing.assert_allclose(slow.max_acceleration[:6], 1.0)
    np.testing.assert_allclose(slow.max_jerk[:6], 10.0)
    np.testing.assert_array_equal(slow.max_acceleration[6], LIMITS.max_acceleration[6])


@pytest.mark.parametrize("scale", [0.0, -0.5, 1.5, float("nan")])
def test_a_scale_outside_zero_to_one_is_refused(scale):
    with pytest.raises(ValueError, match="velocity_scale"):
        MotionLimits.for_piper(velocity_scale=scale)


def test_limits_cannot_be_changed_after_the_fact():
    with pytest.raises(ValueError):
        LIMITS.max_velocity[0] = 10.0


# -- streaming


def test_a_streamed_chunk_is_tracked_at_the_waypoint_times():
    trajectory = tracking_sinusoid(3.0)  # the first 2 s, before it slows down for the end
    motion = run(trajectory, 400)
    on_waypoints = np.isclose(np.mod(motion.time_s + 1e-9, ROW_PERIOD_S), 0.0, atol=1e-6)
    error = np.abs(motion.position - sinusoid(motion.time_s))[on_waypoints & (motion.time_s < 2.0)]
    # Measured: 3.2e-4 rad (arm), 8e-5 m (gripper), from the smoothing of the waypoint velocities.
    assert error.max() < 2e-3


def test_velocity_acceleration_and_jerk_stay_within_the_limits_along_a_chunk():
    assert_within_limits(run(tracking_sinusoid(2.0), 600))


def test_limits_hold_when_switching_to_a_very_different_chunk_mid_motion():
    trajectory = tracking_sinusoid(2.0)
    before = run(trajectory, 100)
    switch_to_a_far_chunk(trajectory, now_s=0.5)
    motion = before + run(trajectory, 600)
    assert_within_limits(motion)
    assert np.abs(motion.velocity).max() > 1.0  # the switch did call for a fast motion (measured 1.53 rad/s)


def test_switching_chunks_mid_motion_has_no_velocity_jump():
    trajectory = tracking_sinusoid(2.0)
    before = run(trajectory, 100)
    switch_to_a_far_chunk(trajectory, now_s=0.5)
    motion = before + run(trajectory, 100)
    assert np.all(np.abs(np.diff(motion.velocity, axis=0)) <= LIMITS.max_acceleration * DT + TOLERANCE)


def test_after_a_switch_the_arm_rejoins_the_new_chunk():
    trajectory = tracking_sinusoid(2.0)
    run(trajectory, 100)
    switch_to_a_far_chunk(trajectory, now_s=0.5)
    motion = run(trajectory, 500)
    error = np.abs(motion.position - sinusoid(0.5 + motion.time_s, FAR_OFFSET, np.pi)).max(axis=1)
    assert error[0] > 1.0
    # Measured: back on the chunk (< 1e-3) 1.5 s after the switch, 1.2 rad away.
    assert error[motion.time_s >= 1.6].max() < 1e-3


def descent_rows(speed: float, rows: int = 12, period: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Joint 2 descending at `speed` rad/s onto a level it then keeps (a grasp height above the table), joint 2 of HOME
    being that level."""
    times = period * np.arange(1, rows + 1)
    points = np.tile(HOME, (rows, 1))
    points[:, 1] += np.maximum(0.0, speed * (0.6 - times))
    return times, points


@pytest.mark.parametrize("speed", [0.2, 0.3, 0.4])
def test_a_descent_that_stops_on_a_row_does_not_pass_below_it(speed):
    times, points = descent_rows(speed)
    trajectory = StreamingTrajectory()
    trajectory.reset(points[0] + (points[0] - points[1]))  # where the row before would have been
    trajectory.set_waypoints(times, points)
    motion = run(trajectory, 400)
    # Measured: within 1e-12 rad of the level. With each row's least-squares slope instead, 0.3 and 0.4 rad/s went
    # 4.3 and 5.5 mrad under it.
    assert motion.position[:, 1].min() > HOME[1] - 5e-4


def test_after_the_last_waypoint_the_trajectory_rests_on_it():
    trajectory = tracking_sinusoid(1.0)  # ends at full speed: too late to stop there, it comes back
    motion = run(trajectory, 600)
    np.testing.assert_allclose(motion.position[-1], sinusoid(1.0), atol=1e-9)
    assert np.abs(motion.velocity[-100:]).max() < 1e-9
    assert motion.finished[-1]


def test_waypoints_already_past_are_skipped():
    trajectory = StreamingTrajectory()
    trajectory.reset(HOME)
    near, far = HOME + 0.1 * AMPLITUDE, HOME + 3.0 * AMPLITUDE
    trajectory.set_waypoints([-0.1, 0.0, 0.5], [far, far, near])
    motion = run(trajectory, 200)
    assert np.all(motion.position <= near + TOLERANCE)
    np.testing.assert_allclose(motion.position[-1], near, atol=1e-9)


def test_hold_from_full_speed_comes_to_rest_within_the_braking_time_and_stays():
    trajectory = StreamingTrajectory()
    trajectory.reset(HOME, LIMITS.max_velocity)
    trajectory.hold()
    motion = run(trajectory, 400)
    stopped = np.all(np.abs(motion.velocity) < 1e-6, axis=1)
    stop_time = motion.time_s[np.argmax(stopped)]
    # v/a + a/j over the DoFs: 3/5 + 5/20 = 0.85 s for the arm. Measured: 0.85 s.
    bound = max(LIMITS.max_velocity / LIMITS.max_acceleration + LIMITS.max_acceleration / LIMITS.max_jerk)
    assert stopped.any() and stop_time <= bound + DT
    assert np.all(stopped[np.argmax(stopped):])
    assert np.abs(motion.position[np.argmax(stopped):] - motion.position[-1]).max() < 1e-12
    assert motion.finished[-1]


def test_limits_hold_while_holding_from_mid_motion():
    trajectory = tracking_sinusoid(2.0)
    before = run(trajectory, 100)
    switch_to_a_far_chunk(trajectory, now_s=0.5)
    during = run(trajectory, 120)  # running at ~1.6 rad/s, accelerating
    trajectory.hold()
    motion = before + during + run(trajectory, 300)
    assert_within_limits(motion)
    assert np.abs(motion.velocity[-1]).max() < 1e-9


def test_hold_is_not_an_instantaneous_stop():
    trajectory = StreamingTrajectory()
    trajectory.reset(HOME, LIMITS.max_velocity)
    trajectory.hold()
    first = trajectory.step()
    np.testing.assert_allclose(np.abs(first.acceleration), LIMITS.max_jerk * DT)
    assert np.all(first.velocity > 0.99 * LIMITS.max_velocity)


def test_waypoints_after_a_hold_take_over_from_the_braking_state_without_a_jump():
    trajectory = tracking_sinusoid(2.0)
    before = run(trajectory, 100)
    trajectory.hold()
    braking = run(trajectory, 20)
    trajectory.set_waypoints(*tracking_waypoints(now_s=0.6))
    motion = before + braking + run(trajectory, 200)
    assert_within_limits(motion)
    assert not trajectory.holding


def test_a_trajectory_starts_by_holding_its_reset_state():
    trajectory = StreamingTrajectory()
    trajectory.reset(HOME, velocity=np.full(DOFS, 0.05))
    motion = run(trajectory, 200)
    assert trajectory.holding
    assert np.abs(motion.velocity[-1]).max() < 1e-9
    assert np.all(motion.position[-1] > HOME)  # it slowed down, it did not snap back


def test_no_waypoints_means_hold():
    trajectory = tracking_sinusoid(2.0)
    run(trajectory, 50)
    trajectory.set_waypoints(np.empty(0), np.empty((0, DOFS)))
    assert trajectory.holding


def test_a_nan_position_in_reset_is_refused():
    trajectory = StreamingTrajectory()
    position = HOME.copy()
    position[2] = np.nan
    with pytest.raises(TrajectoryError, match="joint3"):
        trajectory.reset(position)


def test_a_non_finite_waypoint_is_refused_and_the_previous_ones_kept():
    trajectory = tracking_sinusoid(1.0)
    run(trajectory, 20)
    bad = sinusoid([0.1, 0.2])
    bad[1, 6] = np.inf
    with pytest.raises(TrajectoryError, match="gripper of row 1"):
        trajectory.set_waypoints([0.1, 0.2], bad)
    run(trajectory, 80)
    np.testing.assert_allclose(trajectory.position, sinusoid(0.5), atol=1e-3)  # still on the first chunk


def test_waypoint_times_must_increase():
    trajectory = StreamingTrajectory()
    with pytest.raises(ValueError, match="increase"):
        trajectory.set_waypoints([0.1, 0.1], [HOME, HOME])


def test_waypoints_of_the_wrong_shape_are_refused():
    trajectory = StreamingTrajectory()
    with pytest.raises(ValueError, match="positions must be 2 x 7"):
        trajectory.set_waypoints([0.1, 0.2], np.zeros((2, 6)))


def test_stepping_before_a_reset_is_refused():
    with pytest.raises(TrajectoryError, match="reset"):
        StreamingTrajectory().step()


def executor_loop(mode: str, cycles: int, jitter_rad: float = 0.0, offset_rad: float = 0.0) -> tuple[Run, np.ndarray]:
    """What the executor does: 1 s chunks of the sinusoid every 0.1 s, targets re-read every cycle.

    Each chunk may carry row-to-row jitter and an offset of its own (a tenth of it on the gripper),
    as a policy's successive chunks do. Returns the commands and their error from the clean sinusoid.
    """
    rng = np.random.default_rng(0)
    scale = np.r_[np.ones(6), 0.1]
    aggregator = ChunkAggregator(mode, control_period_s=ROW_PERIOD_S)
    trajectory = StreamingTrajectory()
    trajectory.reset(sinusoid(0.0), sinusoid_velocity(0.0))
    rows = np.arange(50) * ROW_PERIOD_S
    commands = [(trajectory.position, trajectory.velocity, trajectory.acceleration, 0.0, False)]
    for cycle in range(cycles):
        now = cycle * DT
        if cycle % 20 == 0:
            noise = rng.normal(0.0, jitter_rad, (len(rows), DOFS)) + rng.normal(0.0, offset_rad, DOFS)
            aggregator.add(now, sinusoid(now + rows) + noise * scale)
        trajectory.set_waypoints(*aggregator.targets(now))
        s = trajectory.step()
        commands.append((s.position, s.velocity, s.acceleration, now + DT, s.finished))
    motion = Run(*(np.array(column) for column in zip(*commands)))
    return motion, np.abs(motion.position - sinusoid(motion.time_s))


def test_an_executor_loop_fed_by_the_aggregator_tracks_overlapping_chunks():
    _, error = executor_loop("replace", 400)
    # Measured: 3.4e-4 rad (the waypoint smoothing's own error on a clean sine).
    assert error.max() < 2e-3


@pytest.mark.parametrize("mode", ["replace", "temporal_ensemble"])
def test_jittery_disagreeing_chunks_are_followed_within_the_limits(mode):
    motion, error = executor_loop(mode, 600, jitter_rad=1e-3, offset_rad=3e-3)
    assert_within_limits(motion)
    # Measured: 0.007 rad for either: about twice the disagreement between successive chunks.
    assert error.max() < 0.03


def test_resending_the_same_waypoints_every_cycle_changes_nothing():
    once = run(tracking_sinusoid(1.0), 250)
    trajectory = tracking_sinusoid(1.0)
    times = np.arange(0.0, 1.0 + 1e-9, ROW_PERIOD_S)
    positions = []
    for cycle in range(250):
        trajectory.set_waypoints(times - cycle * DT, sinusoid(times))
        positions.append(trajectory.step().position)
    np.testing.assert_allclose(positions, once.position[1:], atol=1e-9)


# -- aggregation


def chunk(values, rows: int = 5) -> np.ndarray:
    """`rows` x 7 targets, row i = values + i (so rows are told apart)."""
    return np.asarray(values, float) + np.arange(rows)[:, None] * np.ones(DOFS)


def test_replace_follows_the_newest_chunk_from_now_on():
    aggregator = ChunkAggregator("replace", control_period_s=0.02)
    aggregator.add(0.0, chunk(0.0))
    aggregator.add(0.04, chunk(10.0))
    times, positions = aggregator.targets(0.05)
    np.testing.assert_allclose(times, [0.01, 0.03, 0.05, 0.07])
    np.testing.assert_array_equal(positions, chunk(10.0)[1:])


def test_a_chunk_arriving_late_does_not_replace_a_newer_one():
    aggregator = ChunkAggregator("replace", control_period_s=0.02)
    aggregator.add(0.04, chunk(10.0))
    aggregator.add(0.0, chunk(0.0))
    np.testing.assert_array_equal(aggregator.targets(0.04)[1], chunk(10.0))


def test_the_temporal_ensemble_is_the_weighted_mean_with_the_oldest_chunk_weighing_most():
    aggregator = ChunkAggregator("temporal_ensemble", control_period_s=0.02, ensemble_decay=0.5)
    aggregator.add(0.0, chunk(0.0))  # rows at 0.00..0.08: 0, 1, 2, 3, 4
    aggregator.add(0.02, chunk(10.0))  # rows at 0.02..0.10: 10, 11, 12, 13, 14
    times, positions = aggregator.targets(0.02)
    np.testing.assert_allclose(times, [0.0, 0.02, 0.04, 0.06, 0.08])
    newer = np.exp(-0.5)  # one control period younger; the oldest weighs exp(0) = 1
    expected = [(1 + 10 * newer) / (1 + newer), (2 + 11 * newer) / (1 + newer),
                (3 + 12 * newer) / (1 + newer), (4 + 13 * newer) / (1 + newer), 14.0]
    np.testing.assert_allclose(positions, np.repeat(np.array(expected)[:, None], DOFS, axis=1))
    assert positions[0, 0] == pytest.approx(4.3979, abs=1e-4)


def test_the_temporal_ensemble_weighs_ages_counted_in_control_periods():
    aggregator = ChunkAggregator("temporal_ensemble", control_period_s=0.02, ensemble_decay=0.1)
    aggregator.add(0.0, np.zeros((5, DOFS)))
    aggregator.add(0.02, np.ones((5, DOFS)))
    aggregator.add(0.06, np.full((5, DOFS), 2.0))  # three periods after the oldest
    _, positions = aggregator.targets(0.06)
    w = np.exp(-0.1 * np.array([0.0, 1.0, 3.0]))
    assert positions[0, 0] == pytest.approx((0 * w[0] + 1 * w[1] + 2 * w[2]) / w.sum())
    assert positions[2, 0] == pytest.approx((1 * w[1] + 2 * w[2]) / (w[1] + w[2]))  # oldest ended at 0.08


def test_one_chunk_alone_is_its_own_ensemble():
    aggregator = ChunkAggregator("temporal_ensemble", control_period_s=0.02)
    aggregator.add(0.0, chunk(3.0))
    np.testing.assert_allclose(aggregator.targets(0.0)[1], chunk(3.0))


def test_first_k_ignores_a_newer_chunk_until_k_rows_are_consumed():
    aggregator = ChunkAggregator("first_k", control_period_s=0.1, first_k=3)
    aggregator.add(0.0, chunk(0.0, rows=10))
    aggregator.add(0.1, chunk(100.0, rows=10))
    times, positions = aggregator.targets(0.15)
    np.testing.assert_allclose(times, np.arange(2, 10) * 0.1 - 0.15)
    np.testing.assert_array_equal(positions, chunk(0.0, rows=10)[2:])  # the rest of the first chunk
    np.testing.assert_array_equal(aggregator.targets(0.3)[1], chunk(100.0, rows=10)[2:])


def test_first_k_commits_the_next_chunk_for_k_rows_from_when_it_takes_over():
    aggregator = ChunkAggregator("first_k", control_period_s=0.1, first_k=3)
    aggregator.add(0.0, chunk(0.0, rows=10))
    aggregator.add(0.1, chunk(100.0, rows=10))
    aggregator.targets(0.3)  # the second chunk takes over at 0.3, committed until 0.6
    aggregator.add(0.35, chunk(200.0, rows=10))
    assert aggregator.targets(0.5)[1][0, 0] == 104.0
    assert aggregator.targets(0.6)[1][0, 0] == 203.0


@pytest.mark.parametrize("mode", AGGREGATION_MODES)
def test_chunks_expire_after_the_last_ones_horizon(mode):
    aggregator = ChunkAggregator(mode, control_period_s=0.02, first_k=2)
    assert aggregator.expired(0.0)
    aggregator.add(0.0, chunk(0.0))  # rows up to 0.08
    assert not aggregator.expired(0.08)
    assert aggregator.expired(0.081)
    assert len(aggregator.targets(0.081)[0]) == 0


@pytest.mark.parametrize(("actions", "period", "reason"), [
    (np.zeros(DOFS), 0.02, "H x 7"),
    (np.zeros((5, 6)), 0.02, "H x 7"),
    (np.zeros((0, DOFS)), 0.02, "empty"),
    (np.where(np.eye(5, DOFS) > 0, np.nan, 0.0), 0.02, "not finite: row 0, joint1 is nan"),
    (np.where(np.eye(5, DOFS, k=6) > 0, np.inf, 0.0), 0.02, "not finite: row 0, gripper is inf"),
    (np.zeros((5, DOFS)), 0.0, "period"),
    (np.zeros((5, DOFS)), -0.02, "period"),
    (np.zeros((5, DOFS)), float("nan"), "period"),
])
def test_bad_chunks_are_refused_with_the_reason(actions, period, reason):
    aggregator = ChunkAggregator("replace", control_period_s=0.02)
    with pytest.raises(ValueError, match=reason):
        aggregator.add(0.0, actions, period)
    assert aggregator.chunk_count == 0


def test_a_chunk_without_a_finite_start_time_is_refused():
    with pytest.raises(ValueError, match="start time"):
        ChunkAggregator().add(float("inf"), np.zeros((5, DOFS)))


def test_an_unknown_aggregation_mode_is_refused():
    with pytest.raises(ValueError, match="temporal_ensemble"):
        ChunkAggregator("average")


def test_chunks_that_no_mode_can_use_are_forgotten():
    aggregator = ChunkAggregator("temporal_ensemble", control_period_s=0.02)
    for start in np.arange(20) * 0.02:
        aggregator.add(start, chunk(0.0))  # 5 rows: each overlaps the next four
    assert aggregator.chunk_count == 5
