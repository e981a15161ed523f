"""Timed waypoints to a jerk-limited 200 Hz joint stream: the Piper's motion limits and Ruckig.

The policy publishes chunks (H joint targets a few tens of ms apart) a few times a second; the driver
wants one joint command every 5 ms. `aggregation.ChunkAggregator` decides which waypoints to follow from
now on, and `StreamingTrajectory` follows them with Ruckig's online generator, so that every command
stays within the velocity, acceleration and jerk limits and a new chunk never makes the arm jump: each
plan starts from the current state.

DoF order everywhere: joint1..joint6 (rad), then the gripper opening (m), as in DRIVER_JOINT_NAMES.
Joint position limits are not enforced here (the safety layer clamps targets before they get here).
"""

from __future__ import annotations

import functools
import math
import statistics
from dataclasses import dataclass

import numpy as np
import ruckig
from ssm_vla.interface import DRIVER_JOINT_NAMES, DRIVER_PERIOD_S
from ssm_vla.robot.description import (
    FIRMWARE_MAX_JOINT_ACCELERATION,
    RobotDescription,
    load_description,
)

DOFS = len(DRIVER_JOINT_NAMES)  # joint1..joint6, gripper opening
CONTROL_PERIOD_S = DRIVER_PERIOD_S  # the driver's 200 Hz joint stream

# Our choices, not the vendor's (the SDK publishes no jerk limit). 20 rad/s^3 takes 0.25 s to build
# up the firmware's 5 rad/s^2, a gentle onset, while a stop from 3 rad/s still takes under a second
# (v/a + a/j = 0.85 s).
ARM_MAX_JERK = 20.0  # rad/s^3
# The gripper opening (0..0.07 m): the URDF allows 0.1 m/s per finger (0.2 m/s of opening); we keep
# the opening itself at 0.1 m/s, fully open to closed in ~0.8 s, gentle on grasped objects.
GRIPPER_MAX_VELOCITY = 0.1  # m/s
GRIPPER_MAX_ACCELERATION = 0.5  # m/s^2
GRIPPER_MAX_JERK = 5.0  # m/s^3

# Times closer than this count as equal: float round-off of chunk stamps and n * dt sums.
TIME_EPS_S = 1e-6
# Through-waypoint states are kept this far inside the limits so that Ruckig's own validation,
# which compares with no tolerance, never refuses them over round-off.
_INSIDE = 1.0 - 1e-6

# The arm looks for a waypoint it can meet among the next rows one by one, then by doubling steps.
_SCAN_ROWS = 16
# Waypoint velocity and acceleration come from a quadratic fitted over this much of the chunk on either
# side (5 rows at 50 Hz): enough to average out a policy's row-to-row jitter, short enough to keep
# the chunk's curvature (measured: 3e-4 rad tracking error on a 0.3 rad, 0.5 Hz sine).
SMOOTHING_HALF_WINDOW_S = 0.1


def _local_derivatives(times: np.ndarray, points: np.ndarray, half_window: int) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at each row from a least-squares quadratic over its neighbours.

    Savitzky-Golay style, on any spacing: the rows within `half_window` on either side (fewer at
    the ends, never under three). A point-wise finite difference turns a row-to-row jitter of sigma into an
    acceleration jitter of about sigma / h^2 (2.5 rad/s^2 for 1 mrad at 50 Hz), which no jerk-limited
    arm could honour.

    The fit is linear in the points, and a policy's chunk rows are evenly spaced: then the fit is two fixed
    count x count matrices, made once per (count, window, spacing), and this costs two small products instead of
    a batched solve (about 100 us, a quarter of the control cycle that takes a new chunk).
    """
    count = len(times)
    if count < 2:
        return np.zeros_like(points), np.zeros_like(points)
    if count == 2:
        slope = (points[1] - points[0]) / (times[1] - times[0])
        return np.array([slope, slope]), np.zeros_like(points)
    half = max(1, half_window)
    steps = np.diff(times)
    spacing = float(steps[0])
    if spacing > 0.0 and float(np.abs(steps - spacing).max()) <= _UNIFORM_SPACING * spacing:
        velocity, acceleration = _even_spacing_operators(count, half, round(spacing, 12))
        return velocity @ points, acceleration @ points
    return _fitted_derivatives(times, points, half)


# Rows whose spacings agree to this fraction count as evenly spaced (chunk stamps carry float round-off).
_UNIFORM_SPACING = 1e-9


@functools.lru_cache(maxsize=64)
def _even_spacing_operators(count: int, half: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The matrices that map evenly spaced rows to their fitted velocity and acceleration (read-only)."""
    velocity, acceleration = _fitted_derivatives(np.arange(count) * spacing, np.eye(count), half)
    velocity.flags.writeable = acceleration.flags.writeable = False
    return velocity, acceleration


def _fitted_derivatives(times: np.ndarray, points: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """The quadratic fits themselves, one small least-squares system per row (any spacing, count >= 3)."""
    count = len(times)
    rows = np.arange(count)
    lo = np.clip(rows - half, 0, count - 3)
    hi = np.clip(rows + half, 2, count - 1)
    offsets = np.arange(-2 * half, 2 * half + 1)
    neighbours = rows[:, None] + offsets[None, :]  # count x window
    inside = (neighbours >= lo[:, None]) & (neighbours <= hi[:, None])
    neighbours = np.clip(neighbours, 0, count - 1)
    dt = np.where(inside, times[neighbours] - times[:, None], 0.0)
    weight = inside.astype(float)
    powers = np.stack([weight, weight * dt, weight * dt**2], axis=-1)  # count x window x 3
    normal = np.einsum("cwi,cwj->cij", powers, np.stack([np.ones_like(dt), dt, dt**2], axis=-1))
    rhs = np.einsum("cwi,cwd->cid", powers, points[neighbours])
    coefficients = np.linalg.solve(normal, rhs)  # count x 3 x dofs: p, v, a/2 about each row
    return coefficients[:, 1], 2.0 * coefficients[:, 2]


def _shape_preserving(times: np.ndarray, points: np.ndarray, velocity: np.ndarray,
                      acceleration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Limit fitted through-states so that the path between rows keeps the rows' shape (Fritsch-Carlson).

    A least-squares slope looks past its row: on the first row of a stretch where a descent stops (a grasp
    height just above the table) it still points down, and the arm passes below that row before coming back.
    Measured: 5.5 mrad at 0.4 rad/s with 0.1 s rows, some 3 mm at the tool at half a metre's reach, the size of
    the dip under the workspace floor that latched an e-stop in an evaluation.

    So each row's velocity keeps the direction of the secants on both sides of it, at most three times the
    smaller one (monotone cubic Hermite), and is zero where they disagree or one is flat: there the row is a
    turning point. A turning point's acceleration may only curve away from the side the arm came from, so the
    arm turns there instead of beyond it. Row 0 has only the secant after it (the arm's own state comes before).
    """
    if len(times) < 2:
        return velocity, acceleration
    before = np.empty_like(points)  # each row's secant from the row before, and to the row after
    after = np.zeros_like(points)  # the last row is a stop anyway
    np.divide(np.diff(points, axis=0), np.diff(times)[:, None], out=after[:-1])
    before[1:], before[0] = after[:-1], after[0]
    turning = before * after <= 0.0
    bound = 3.0 * np.minimum(np.abs(before), np.abs(after))
    direction = np.sign(after)
    speed = np.minimum(np.maximum(velocity * direction, 0.0), bound)
    speed[turning] = 0.0
    curve = np.sign(after - before)
    acceleration = np.where(turning, np.maximum(acceleration * curve, 0.0) * curve, acceleration)
    return speed * direction, acceleration


class TrajectoryError(RuntimeError):
    """The trajectory generator cannot follow its input (non-finite state or target, a Ruckig error)."""


def _vector(value, name: str) -> np.ndarray:
    array = np.array(value, dtype=float)
    if array.shape != (DOFS,):
        raise ValueError(f"{name} must hold {DOFS} values ({', '.join(DRIVER_JOINT_NAMES)}); "
                         f"got shape {np.shape(value)}")
    return array


def _check_finite(array: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        index = np.argwhere(bad)[0]
        where = DRIVER_JOINT_NAMES[index[-1]] + (f" of row {index[0]}" if array.ndim == 2 else "")
        raise TrajectoryError(f"{name} is not finite: {where} is {array[tuple(index)]}")


@dataclass(frozen=True, eq=False)
class MotionLimits:
    """Symmetric per-DoF limits (joint1..joint6 in rad, gripper opening in m), all positive."""

    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "max_jerk"):
            value = np.array(getattr(self, name), dtype=float)
            if value.shape != (DOFS,):
                raise ValueError(f"{name} must hold {DOFS} values; got shape {value.shape}")
            if not (np.all(np.isfinite(value)) and np.all(value > 0)):
                raise ValueError(f"{name} must be finite and positive; got {value.tolist()}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)

    @classmethod
    def for_piper(
        cls,
        description: RobotDescription | None = None,
        velocity_scale: float = 1.0,
        acceleration_scale: float = 1.0,
        jerk: float = ARM_MAX_JERK,
    ) -> MotionLimits:
        """The Piper's limits: URDF speeds capped by the firmware, the firmware's acceleration, our jerk.

        The scales (0, 1] slow the arm joints only (e.g. a careful first run); the gripper keeps its
        own limits, already conservative.
        """
        for name, scale in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
            if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
                raise ValueError(f"{name} must be in (0, 1]; got {scale}")
        if not (math.isfinite(jerk) and jerk > 0.0):
            raise ValueError(f"jerk must be finite and positive; got {jerk}")
        description = description or load_description()
        arm_velocity = [description.max_speed(joint.name) * velocity_scale for joint in description.arm]
        arm_count = len(arm_velocity)
        return cls(
            max_velocity=np.array([*arm_velocity, GRIPPER_MAX_VELOCITY]),
            max_acceleration=np.array([FIRMWARE_MAX_JOINT_ACCELERATION * acceleration_scale] * arm_count
                                      + [GRIPPER_MAX_ACCELERATION]),
            max_jerk=np.array([jerk] * arm_count + [GRIPPER_MAX_JERK]),
        )

    def stopping_time_s(self, velocity) -> float:
        """Upper bound on the time to stop from `velocity` at zero acceleration: max over DoFs of v/a + a/j."""
        v = np.abs(_vector(velocity, "velocity"))
        a, j = self.max_acceleration, self.max_jerk
        return float(np.max(np.where(v > 0, v / a + a / j, 0.0)))


@dataclass(frozen=True, eq=False)
class Sample:
    """One control cycle's command: the state dt after the previous one."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    time_s: float  # since the last reset(), set_waypoints() or hold()
    finished: bool  # at rest: past the last waypoint and arrived, or holding and stopped


class StreamingTrajectory:
    """Ruckig's online generator following timed waypoints, one `step()` per control cycle.

    Towards each waypoint Ruckig plans from the current state (position, velocity, acceleration) to
    arrive exactly at the waypoint's time (`minimum_duration`) with the velocity and acceleration
    the waypoints imply, so the arm flows through them instead of stopping at each, and passes
    through them on schedule. A waypoint the arm cannot meet on time (too far behind, or a
    new chunk that disagrees with the current motion) is skipped for the first one it can meet, so
    the arm rejoins the chunk as soon as the limits allow rather than chasing where the chunk was.
    Ruckig keeps every state within the limits, and every plan starts from the state reached: a
    new chunk never makes the velocity or acceleration jump.

    Starts holding: after `reset()` from a measured state, `step()` brings the arm to rest until
    waypoints arrive.
    """

    def __init__(self, limits: MotionLimits | None = None, dt: float = CONTROL_PERIOD_S):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and positive; got {dt}")
        self._limits = limits if limits is not None else MotionLimits.for_piper()
        self._dt = float(dt)
        self._otg = ruckig.Ruckig(DOFS, self._dt)
        self._probe = ruckig.Ruckig(DOFS)  # trial plans, kept apart from the online one
        self._probe_trajectory = ruckig.Trajectory(DOFS)
        self._probe_error = ""
        self._input = ruckig.InputParameter(DOFS)
        self._output = ruckig.OutputParameter(DOFS)
        self._input.max_velocity = self._limits.max_velocity.tolist()
        self._input.max_acceleration = self._limits.max_acceleration.tolist()
        self._input.max_jerk = self._limits.max_jerk.tolist()
        self._ready = False
        self._holding = True
        self._clear_waypoints()
        self._target: tuple | None = None  # what the Ruckig input aims at: ("hold",), ("rest",), ("waypoint", i)
        self._steps = 0

    @property
    def limits(self) -> MotionLimits:
        return self._limits

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def position(self) -> np.ndarray:
        return np.array(self._input.current_position)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._input.current_velocity)

    @property
    def acceleration(self) -> np.ndarray:
        return np.array(self._input.current_acceleration)

    @property
    def holding(self) -> bool:
        return self._holding

    def reset(self, position, velocity=None, acceleration=None) -> None:
        """Start from a measured state (zero velocity and acceleration unless given); holds until waypoints arrive.

        Drops the waypoints: call it to (re)synchronise with the arm, not every cycle. A measured
        velocity beyond the limits is accepted: Ruckig brings it back within them.
        """
        state = [_vector(position, "position"),
                 np.zeros(DOFS) if velocity is None else _vector(velocity, "velocity"),
                 np.zeros(DOFS) if acceleration is None else _vector(acceleration, "acceleration")]
        for name, value in zip(("reset position", "reset velocity", "reset acceleration"), state):
            _check_finite(value, name)
        self._input.current_position, self._input.current_velocity, self._input.current_acceleration = (
            value.tolist() for value in state)
        self._otg.reset()
        self._ready = True
        self._clear_waypoints()
        self._holding = True
        self._target = None
        self._steps = 0

    def set_waypoints(self, times_s, positions) -> None:
        """Follow these H waypoints (H x 7) at times relative to now (t=0: this cycle), from the current state.

        Times must increase strictly. Waypoints at or before now are skipped (they cannot be reached in
        no time). After the last waypoint's time the arm comes to rest on it. No waypoints: hold().
        Sending the same waypoints again (e.g. every cycle) leaves the motion as it is.
        """
        times = np.asarray(times_s, dtype=float)
        points = np.asarray(positions, dtype=float)
        if times.ndim != 1:
            raise ValueError(f"times_s must be one-dimensional; got shape {times.shape}")
        if points.shape != (len(times), DOFS):
            raise ValueError(f"positions must be {len(times)} x {DOFS} (one row per time); got shape {points.shape}")
        if not np.all(np.isfinite(times)):
            raise TrajectoryError(f"waypoint times are not finite: {times.tolist()}")
        _check_finite(points, "waypoint positions")
        if len(times) == 0:
            self.hold()
            return
        if np.any(np.diff(times) <= 0.0):
            raise ValueError("waypoint times must increase strictly")
        if self._continue_with(times, points):
            return
        velocities, accelerations = self._through_states(times, points)
        kept = self._kept_target(times, points)
        if kept is not None:
            # The waypoint in flight is still wanted: keep its plan, with its state as first estimated
            # (the estimate moves when rows before now drop out of the chunk).
            velocities[kept] = self._velocities[self._target[1]]
            accelerations[kept] = self._accelerations[self._target[1]]
        self._times, self._positions = times, points
        self._velocities, self._accelerations = velocities, accelerations
        self._floor = 0 if kept is None else kept
        self._target = None if kept is None else ("waypoint", kept)
        self._holding = False
        self._steps = 0

    def hold(self) -> None:
        """Stop as fast as the limits allow and stay stopped: the watchdog's and e-stop's safe hold.

        Ruckig's velocity interface with target velocity 0, each DoF unsynchronised: every joint brakes
        in its own minimum time, within its acceleration and jerk limits (never an instantaneous stop;
        from v at zero acceleration it takes at most v/a + a/j). This is faster than a position target
        at the current position, which must come back after the overshoot that braking takes. Lasts
        until set_waypoints() or reset(); keep calling step().
        """
        self._clear_waypoints()
        if not self._holding:
            self._steps = 0
            self._target = None
        self._holding = True

    def step(self) -> Sample:
        """Advance one dt: the command for this cycle."""
        if not self._ready:
            raise TrajectoryError("step() before reset(): the trajectory starts from a measured joint state")
        try:
            self._aim(self._next_target())
            result = self._otg.update(self._input, self._output)
        except ruckig.RuckigError as exc:
            self._target = None
            raise TrajectoryError(f"ruckig refused the input: {str(exc).strip()}") from exc
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            target, self._target = self._target, None
            raise TrajectoryError(f"ruckig failed with Result.{result.name} towards {target}")
        self._output.pass_to_input(self._input)
        self._steps += 1
        last = self._target[0] != "waypoint" or self._target[1] == len(self._times) - 1
        return Sample(
            position=np.array(self._output.new_position),
            velocity=np.array(self._output.new_velocity),
            acceleration=np.array(self._output.new_acceleration),
            time_s=self._steps * self._dt,
            finished=result == ruckig.Result.Finished and last,
        )

    # -- internals

    def _clear_waypoints(self) -> None:
        self._times = np.empty(0)
        self._positions = self._velocities = self._accelerations = np.empty((0, DOFS))
        self._floor = 0  # waypoints before this one are not aimed at again: passed or skipped

    def _continue_with(self, times: np.ndarray, points: np.ndarray) -> bool:
        """Are these the waypoints being followed, or the rest of them? Then only their clock moves.

        The executor may re-send the aggregator's targets every cycle; the rows already past drop
        out of them, which would otherwise shift the smoothed states of the first rows left.
        """
        if self._holding or self._target is None or not 0 < len(times) <= len(self._times):
            return False
        dropped = len(self._times) - len(times)
        due = self._times[dropped:] - self._steps * self._dt
        if np.abs(due - times).max() > TIME_EPS_S or not np.array_equal(self._positions[dropped:], points):
            return False
        self._times, self._positions = times, points
        self._velocities, self._accelerations = self._velocities[dropped:], self._accelerations[dropped:]
        self._floor = max(self._floor - dropped, 0)
        if self._target[0] == "waypoint":
            if self._target[1] < dropped:
                self._target = None  # aimed at a row now gone: it was due, so aim afresh
            else:
                self._target = ("waypoint", self._target[1] - dropped)
        self._steps = 0
        return True

    def _kept_target(self, times: np.ndarray, points: np.ndarray) -> int | None:
        """Index in the new waypoints of the one aimed at now, if they hold it unchanged."""
        if self._holding or self._target is None or self._target[0] != "waypoint":
            return None
        index = self._target[1]
        if index == len(self._times) - 1:
            return None  # the plan may be the stop at the end, which a longer chunk does not want
        due = self._times[index] - self._steps * self._dt
        if due <= TIME_EPS_S:
            return None
        match = int(np.argmin(np.abs(times - due)))
        if match == len(times) - 1:
            return None  # the new chunk ends there: the arm is to stop on it, not pass it
        if abs(times[match] - due) > TIME_EPS_S or not np.array_equal(points[match], self._positions[index]):
            return None
        return match

    def _through_states(self, times: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration to pass each waypoint with, made valid for Ruckig.

        Acceleration matters as much as velocity: arriving at every waypoint with zero acceleration
        would need the jerk to swing the acceleration to and fro within each waypoint period, which the
        jerk limit cannot do, and the arm would lag behind a curving chunk.
        """
        spacing = statistics.median(np.diff(times).tolist()) if len(times) > 1 else 1.0  # np.median: 20 us
        half_window = max(1, round(SMOOTHING_HALF_WINDOW_S / spacing))
        velocity, acceleration = _shape_preserving(times, points, *_local_derivatives(times, points, half_window))
        velocity[-1] = acceleration[-1] = 0.0  # arrive at rest on the last waypoint: never overshoot it
        v_max = self._limits.max_velocity * _INSIDE
        a_max = self._limits.max_acceleration * _INSIDE
        j_max = self._limits.max_jerk
        velocity = np.clip(velocity, -v_max, v_max)
        # Ruckig refuses a target whose acceleration implies the velocity limit was crossed just before
        # (|v| + a^2/2j > v_max); and a plan may end between cycles, after which the state runs on at
        # constant acceleration for up to dt (|v| + |a| dt). Bound |a| so that both stay within v_max.
        room = v_max - np.abs(velocity)
        bound = np.minimum(a_max, j_max * (np.sqrt(self._dt**2 + 2.0 * room / j_max) - self._dt)) * _INSIDE
        return velocity, np.clip(acceleration, -bound, bound)

    def _next_target(self) -> tuple:
        if self._holding:
            return ("hold",)
        now = self._steps * self._dt
        if now + TIME_EPS_S >= self._times[-1]:
            return ("rest",)
        return ("waypoint", max(int(np.searchsorted(self._times, now + TIME_EPS_S, side="right")), self._floor))

    def _aim(self, target: tuple) -> None:
        """Point the Ruckig input at `target`; an unchanged input means Ruckig keeps following its plan."""
        if target == self._target:
            return
        inp = self._input
        inp.minimum_duration = None
        inp.target_velocity = inp.target_acceleration = [0.0] * DOFS
        if target[0] == "hold":
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.synchronization = ruckig.Synchronization.No
        else:
            inp.control_interface = ruckig.ControlInterface.Position
            inp.synchronization = ruckig.Synchronization.Time
            if target[0] == "waypoint":
                target = ("waypoint", self._intercept(target[1]))
            else:
                inp.target_position = self._positions[-1].tolist()
        self._target = target

    def _intercept(self, first: int) -> int:
        """Aim at the first waypoint from `first` on that the arm can meet on time; returns its index.

        Two reasons a waypoint cannot be met on time: the arm is too far from it, or its time falls in
        one of Ruckig's blocked intervals (with a non-zero target velocity some durations longer than
        the fastest are infeasible, and Ruckig would pick one past the interval, possibly seconds late
        and by a detour). Found by trying the next rows one by one, then doubling steps and bisection:
        trial plans of ~15 us each, one or two in steady tracking, at most ~25. When none can be met,
        the arm heads for the last waypoint, to stop there (time-optimal, so no detour); a chunk that
        arrives meanwhile takes over.
        """
        last = len(self._times) - 1
        behind, index = first - 1, None
        for candidate in self._candidates(first, last):
            if self._on_time(candidate):
                index = candidate
                break
            behind = candidate
        if index is None:
            self._aim_at_waypoint(last, at_rest=True)
            if not math.isfinite(self._probe_duration()):
                raise TrajectoryError(f"ruckig cannot plan towards the last waypoint: {self._probe_error}")
            self._floor = last
            return last
        if index - behind > 1:
            while index - behind > 1:
                middle = (index + behind) // 2
                if self._on_time(middle):
                    index = middle
                else:
                    behind = middle
            self._on_time(index)  # leave the input aimed at it
        self._floor = index
        return index

    @staticmethod
    def _candidates(first: int, last: int):
        """Waypoints to try: the next _SCAN_ROWS one by one (meetability has holes), then doubling steps."""
        yield from range(first, min(first + _SCAN_ROWS, last + 1))
        step = _SCAN_ROWS
        while first + step < last:
            step *= 2
            yield min(first + step, last)

    def _on_time(self, index: int) -> bool:
        """Aim the input at waypoint `index`, to arrive at its time: can the arm make it?"""
        self._aim_at_waypoint(index)
        remaining = self._times[index] - self._steps * self._dt
        if remaining <= TIME_EPS_S:
            return False
        self._input.minimum_duration = remaining
        return self._probe_duration() <= remaining + TIME_EPS_S

    def _aim_at_waypoint(self, index: int, at_rest: bool = False) -> None:
        inp = self._input
        inp.minimum_duration = None
        inp.target_position = self._positions[index].tolist()
        if at_rest:
            inp.target_velocity = inp.target_acceleration = [0.0] * DOFS
        else:
            inp.target_velocity = self._velocities[index].tolist()
            inp.target_acceleration = self._accelerations[index].tolist()

    def _probe_duration(self) -> float:
        """Duration of the plan the input asks for, computed aside from the online plan.

        Infinite when Ruckig cannot compute it: on rare valid inputs its profile search fails
        numerically ("error in step 1"); such a waypoint counts as one the arm cannot meet.
        """
        try:
            result = self._probe.calculate(self._input, self._probe_trajectory)
        except ruckig.RuckigError as exc:
            self._probe_error = str(exc).strip().splitlines()[0]
            return math.inf
        if result != ruckig.Result.Working:
            self._probe_error = f"Result.{result.name}"
            return math.inf
        return self._probe_trajectory.duration
