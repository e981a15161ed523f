"""An independent check of the executor's output: the joint command stream against the Piper's limits.

ROS-free. Commands (and the measured arm) are recorded as they arrive and checked afterwards, so the
callbacks that record them stay cheap and a check can look at measurements that came just after a
command.

The executor plans its commands one command period apart, so the monitor differentiates over that
nominal period, not over message stamps (a timer-driven executor on sim time stamps several commands
with one /clock tick). Velocity is the first difference over the period, acceleration the second,
jerk the third; each is compared with the limits the executor plans within (MotionLimits), times
(1 + tolerance). Two things start the differences again:
- a gap (no command for `gap_s` of wall time: the executor sent nothing, e.g. without fresh joint
  states): the first command after it must be within one full-speed step of the last one before it,
  or at the measured arm (the arm held there meanwhile, or something else moved it);
- a jump to the measured arm (within a few full-speed steps of a measurement taken within
  `measured_window_s` of the command, by arrival or by the driver's and the executor's stamps):
  a hold where the arm is after something else moved it (a sim reset, a push); it asks for no motion.
The driver quantises targets (AgileX takes joint targets in 0.001 degree steps, the opening in 0.001 mm):
an n-th difference below 2^(n-1) times that resolution is within what quantisation alone makes of a
planned stream, and is not judged. A few-microradian settle of Ruckig's last sample otherwise reads as a
large jerk over a 5 ms period. The price: jerk (the third difference) is judged only from about 28x its
limit up at 200 Hz; velocity from 0.001x and acceleration from 0.3x.
The gripper's derivatives are not checked at its end stops: the executor clips the opening there
(Ruckig passes a waypoint at the stop with some velocity) and the fingers stop at the stop whatever
is commanded.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from itertools import pairwise
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ssm_vla.robot.description import RobotDescription, load_description

from ssm_vla_policy.execution.trajectory import CONTROL_PERIOD_S, MotionLimits

DRIVER_RESOLUTION = np.array([np.deg2rad(0.001)] * 6 + [1e-6])  # rad per arm joint, m of gripper opening
AT_ARM_STEPS = 4  # how near (in full-speed steps) a jump must land to the measured arm to count as a hold there
STILL_RAD = 1e-4  # a command within this of the previous one (every joint, rad; gripper m) is holding
COMMAND_STREAM_FILE = "command_stream.npz"  # what the monitor saw, for a look at a violation afterwards


def unseen_commands(sequence: int, last: int) -> tuple[int, int]:
    """(lost, unseen_at_start) before a command numbered `sequence` by its publisher, when the last one this monitor
    got was numbered `last` (0: none yet). Each executor process's publisher numbers its messages from 1, so a
    number at or below the last (or the very first one) is a new process, whose commands before the first seen
    here went out before this subscription matched it; a number further on skips commands that were lost."""
    if sequence <= 0:  # the middleware gives no numbers
        return 0, 0
    if last <= 0 or sequence <= last:
        return 0, sequence - 1
    return sequence - last - 1, 0


@dataclass(frozen=True)
class LimitViolation:
    time_s: float  # wall time the command arrived (the monitor's clock)
    kind: str  # position | velocity | acceleration | jerk | jump_after_gap | non_finite | layout
    joint: int  # 0..5 arm joints, 6 gripper; -1 for the whole command
    value: float
    limit: float

    def __str__(self) -> str:
        where = "command" if self.joint < 0 else ("gripper" if self.joint == 6 else f"joint{self.joint + 1}")
        return f"{self.kind} of {where}: {self.value:.4g} > {self.limit:.4g}"


@dataclass
class Analysis:
    violations: list[LimitViolation]
    peak_ratio: dict[str, float]  # the largest fraction of each limit seen
    holds_at_measured: int  # jumps to the measured arm
    commands_lost: int = 0  # sent by the executor but never seen here (the differences start again after each loss)
    # A new executor process's first commands, sent before this monitor's subscription matched its publisher (DDS
    # discovery of a new process took up to 2.4 s on a busy machine): their count, and in how many executor lives.
    # The first command seen is then not judged against the old executor's last one.
    commands_unseen_at_start: int = 0
    late_starts: int = 0


@dataclass
class CommandMonitor:
    limits: MotionLimits
    description: RobotDescription
    period_s: float = CONTROL_PERIOD_S
    tolerance: float = 0.05  # floating point and Ruckig's sampling; a real violation is far beyond it
    # time without a command that counts as a gap: more than two periods at 200 Hz, between the commands' own
    # stamps where they have them (a late delivery here is no gap), else between their arrivals. The executor
    # goes silent for as little as one cycle when its state watchdog trips, and then starts again from the
    # measured arm; a longer threshold would judge that restart's first command as a step of the moving stream.
    gap_s: float = 0.012
    position_tolerance_rad: float = 0.011  # the safety layer's limit_tolerance_rad, plus rounding
    measured_window_s: float = 0.1
    times: list[float] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)  # the executor's stamp of each command (else its arrival)
    all_stamped: bool = True  # every command so far came with the executor's stamp
    # index of a command -> how many the executor sent just before it that never reached this monitor
    lost_before: dict[int, int] = field(default_factory=dict)
    # index of the first command seen from a new executor process -> how many it sent before that one
    unseen_at_start: dict[int, int] = field(default_factory=dict)
    malformed: list[LimitViolation] = field(default_factory=list)
    measured_times: list[float] = field(default_factory=list)
    measured: list[np.ndarray] = field(default_factory=list)
    measured_stamps: list[float] = field(default_factory=list)  # the driver's stamp of each (nan: unknown)

    @classmethod
    def for_piper(cls, velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
                  period_s: float = CONTROL_PERIOD_S) -> CommandMonitor:
        description = load_description()
        return cls(MotionLimits.for_piper(description, velocity_scale, acceleration_scale), description, period_s)

    # -- recording (cheap: called from callbacks) ------------------------------------------------------
    def add(self, time_s: float, command, stamp_s: float | None = None, lost_before: int = 0,
            unseen_at_start: int = 0) -> None:
        """One joint command as sent (joint1..6 rad, gripper opening m), received at wall time time_s, stamped
        stamp_s by the executor (if known); lost_before: commands the executor sent just before it that never
        arrived (from the publisher's sequence numbers). A reliable publisher keeps only its last 10 for a reader
        that falls behind, and a lost command would read as a step twice as long. unseen_at_start: this is the
        first command seen from a new executor process, which had sent that many before it (see unseen_commands)."""
        q = np.asarray(command, dtype=float)
        if q.shape != (7,):
            self.malformed.append(LimitViolation(time_s, "layout", -1, float(q.size), 7.0))
        elif not np.all(np.isfinite(q)):
            self.malformed.append(LimitViolation(time_s, "non_finite", -1, float("nan"), 0.0))
        else:  # commands first: a reader on another thread bisects `times` and then indexes `commands`
            if lost_before > 0:
                self.lost_before[len(self.commands)] = lost_before
            if unseen_at_start > 0:
                self.unseen_at_start[len(self.commands)] = unseen_at_start
            self.commands.append(q)
            self.all_stamped = self.all_stamped and stamp_s is not None
            self.stamps.append(time_s if stamp_s is None else stamp_s)
            self.times.append(time_s)

    def add_measured(self, time_s: float, positions, stamp_s: float | None = None) -> None:
        """The measured arm (joint1..6 rad, gripper m) received at wall time time_s, stamped stamp_s by the driver."""
        self.measured.append(np.asarray(positions, dtype=float)[:7])
        self.measured_stamps.append(float("nan") if stamp_s is None else stamp_s)
        self.measured_times.append(time_s)

    def save(self, path) -> None:
        """Everything recorded, as arrays (numpy .npz), for a look at a violation after the run."""
        def pairs(counts: dict[int, int]) -> np.ndarray:
            return np.array(sorted(counts.items()), dtype=int).reshape(-1, 2)

        np.savez_compressed(path, times=np.array(self.times), stamps=np.array(self.stamps),
                            commands=np.array(self.commands).reshape(-1, 7), lost_before=pairs(self.lost_before),
                            unseen_at_start=pairs(self.unseen_at_start),
                            measured_times=np.array(self.measured_times),
                            measured_stamps=np.array(self.measured_stamps),
                            measured=np.array(self.measured).reshape(-1, 7))

    # -- the checks ------------------------------------------------------------------------------------
    def full_speed_steps(self) -> np.ndarray:
        """The most one command may move each DoF (its full speed for one period, with the tolerance)."""
        return self.limits.max_velocity * self.period_s * (1 + self.tolerance)

    def _at_arm(self, time_s: float, stamp_s: float, q: np.ndarray, steps: np.ndarray) -> bool:
        # Near the command by arrival here or by the graph's clock, where both streams carry it: this process may
        # take one stream far later than the other (a chunk flood keeps it busy), and the executor's clock may lag
        # the driver's stamps (across a reset's jump in sim time its /clock can come after the states).
        windows = [(self.measured_times, time_s)]
        if self.all_stamped and self.measured_stamps and np.isfinite(self.measured_stamps[-1]):
            windows.append((self.measured_stamps, stamp_s))
        for keys, at in windows:
            lo = bisect_left(keys, at - self.measured_window_s)
            hi = bisect_right(keys, at + self.measured_window_s)
            if any(np.all(np.abs(q - m) <= AT_ARM_STEPS * steps) for m in self.measured[lo:hi]):
                return True
        return False

    def analyse(self, skip: Sequence[tuple[float, float]] = ()) -> Analysis:
        """The checks over every command, except those received within a `skip` window (start, end) of wall
        time; the differences start again after each window."""
        def skipped(t: float) -> bool:
            return any(start <= t <= end for start, end in skip)

        violations = [v for v in self.malformed if not skipped(v.time_s)]
        peak = {"velocity": 0.0, "acceleration": 0.0, "jerk": 0.0}
        steps = self.full_speed_steps()
        holds = 0
        run: list[np.ndarray] = []  # commands since the differences last started again, newest last
        previous_t = None
        for i, (t, stamp, q) in enumerate(zip(self.times, self.stamps, self.commands)):
            if skipped(t):
                run, previous_t = [], None
                continue
            violations += self._position(t, q)
            if i in self.lost_before or i in self.unseen_at_start:  # what the arm was asked in between is unknown:
                # the differences start again
                run, previous_t = [q], stamp
                continue
            excess = np.abs(q - run[-1]) / steps if run else np.zeros(7)
            jump = bool(np.any(excess > 1.0))
            if previous_t is not None and stamp - previous_t > self.gap_s:
                if jump and not self._at_arm(t, stamp, q, steps):
                    worst = int(np.argmax(excess))
                    violations.append(LimitViolation(t, "jump_after_gap", worst, float(abs(q[worst] - run[-1][worst])),
                                                     float(steps[worst])))
                run = []
            elif jump and self._at_arm(t, stamp, q, steps):
                run = []
                holds += 1
            run = [*run[-3:], q]
            violations += self._derivatives(t, run, peak)
            previous_t = stamp
        return Analysis(violations, peak, holds, sum(self.lost_before.values()), sum(self.unseen_at_start.values()),
                        len(self.unseen_at_start))

    def _position(self, time_s: float, q: np.ndarray) -> list[LimitViolation]:
        out = []
        for i, joint in enumerate(self.description.arm):
            if max(joint.lower - q[i], q[i] - joint.upper) > self.position_tolerance_rad:
                out.append(LimitViolation(time_s, "position", i, float(q[i]),
                                          joint.upper if q[i] > joint.upper else joint.lower))
        if not -1e-6 <= q[6] <= self.description.gripper_max_opening + 1e-6:
            out.append(LimitViolation(time_s, "position", 6, float(q[6]), self.description.gripper_max_opening))
        return out

    def _derivatives(self, time_s: float, run: list[np.ndarray], peak: dict[str, float]) -> list[LimitViolation]:
        opening = self.description.gripper_max_opening
        at_stop = any(q[6] <= 1e-9 or q[6] >= opening - 1e-9 for q in run)
        out = []
        checks = (("velocity", 1, self.limits.max_velocity), ("acceleration", 2, self.limits.max_acceleration),
                  ("jerk", 3, self.limits.max_jerk))
        for kind, order, limit in checks:
            if len(run) <= order:
                break
            difference = np.abs(np.diff(np.array(run[-order - 1:]), n=order, axis=0)[0])
            # the driver quantises every target to its resolution q; an n-th difference of quantised values can
            # differ from the planned one by up to 2^(n-1) q, which is no motion asked for
            difference[difference < DRIVER_RESOLUTION * 2 ** (order - 1)] = 0.0
            value = difference / self.period_s**order
            if at_stop:
                value[6] = 0.0
            ratio = value / limit
            worst = int(np.argmax(ratio))
            peak[kind] = max(peak[kind], float(ratio[worst]))
            if ratio[worst] > 1 + self.tolerance:
                out.append(LimitViolation(time_s, kind, worst, float(value[worst]), float(limit[worst])))
        return out

    # -- what happened when (from the raw stream; cheap enough to ask during a run) ---------------------
    def moving_at(self, time_s: float) -> bool:
        """Whether the last two commands before time_s differ (the arm was being driven)."""
        i = bisect_right(self.times, time_s)
        return i >= 2 and float(np.max(np.abs(self.commands[i - 1] - self.commands[i - 2]))) > STILL_RAD

    def held_from(self, after_s: float, until_s: float, still_for_s: float = 0.1) -> float | None:
        """The first wall time >= after_s from which the stream holds (commands still, or none at all) up to
        until_s, if that hold lasts at least still_for_s; None otherwise."""
        lo, hi = bisect_left(self.times, after_s), bisect_right(self.times, until_s)
        last_q = self.commands[lo - 1] if lo > 0 else None
        start: float | None = after_s
        for t, q in zip(self.times[lo:hi], self.commands[lo:hi]):
            if last_q is not None and float(np.max(np.abs(q - last_q))) > STILL_RAD:
                start = None  # moved: a hold (if any) starts later
            elif start is None:
                start = t
            last_q = q
        if start is None and hi > lo and until_s - self.times[hi - 1] >= still_for_s:
            start = self.times[hi - 1]  # the stream stopped while moving: the driver holds the last target
        if start is None:
            return None
        return start if until_s - start >= still_for_s else None

    def stopping_time_s(self, start_s: float, end_s: float) -> float:
        """An upper bound on the time the executor's jerk-limited stop takes from the fastest the stream moved in
        [start_s, end_s]: per DoF v/a to shed the speed, plus 2a/j to swing the acceleration from +a to -a and
        back to 0 (a stop may begin while the arm still accelerates)."""
        lo, hi = bisect_left(self.times, start_s), bisect_right(self.times, end_s)
        if hi - lo < 2:
            return 0.0
        speed = np.max(np.abs(np.diff(np.array(self.commands[lo:hi]), axis=0)), axis=0) / self.period_s
        a, j = self.limits.max_acceleration, self.limits.max_jerk
        return float(np.max(np.where(speed > STILL_RAD / self.period_s, speed / a + 2 * a / j, 0.0)))

    def moved_between(self, start_s: float, end_s: float) -> bool:
        """Whether any two consecutive commands in [start_s, end_s] differ (the arm was driven)."""
        lo, hi = bisect_left(self.times, start_s), bisect_right(self.times, end_s)
        span = self.commands[lo:hi]
        return any(float(np.max(np.abs(b - a))) > STILL_RAD for a, b in pairwise(span))

    def state_gap(self, start_s: float, end_s: float, margin_s: float = 2.0) -> tuple[float, float] | None:
        """(the stamp of the last measurement before, the first after) the longest gap in the driver's stamps of
        the measurements received within margin_s of [start_s, end_s] (wall): where a fault kept good states from
        the stack, on the graph's clock. From stamps, not arrivals: this process may be far behind on a busy
        machine, and what arrived by some wall time says little about what the stack had. None: no gap."""
        lo = bisect_left(self.measured_times, start_s - margin_s)
        hi = bisect_right(self.measured_times, end_s + margin_s)
        stamps = np.sort([s for s in self.measured_stamps[lo:hi] if np.isfinite(s)])
        if len(stamps) < 2:
            return None
        i = int(np.argmax(np.diff(stamps)))
        return float(stamps[i]), float(stamps[i + 1])

    def commands_stamped(self, after_s: float, before_s: float) -> list[float]:
        """The executor's stamps of its commands stamped in (after_s, before_s), in arrival order."""
        return [stamp for stamp in self.stamps if after_s < stamp < before_s]

    def commands_between(self, start_s: float, end_s: float) -> int:
        return bisect_right(self.times, end_s) - bisect_left(self.times, start_s)
