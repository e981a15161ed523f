"""The safety layer between a planned trajectory and the Piper driver. ROS-free: times are plain seconds.

The driver reads a missing joint as 0 rad and has no watchdog, so every command the executor sends
passes through here first. Each rule is a small pure function returning a `Violation` (or None when
the rule holds); `SafetyLayer` runs them all for one command cycle and returns every rule the
command breaks at once, so the executor can log all of them, then `respond` says what to do:

- SEND: no violation; publish the command (unless `SafetyConfig.dry_run`).
- HOLD: reject this command and keep the last sent target. For the rules a correct trajectory can
  trip near an edge (a joint limit, a speed, a jump, a stale stream): the last target was checked,
  so holding it is safe, and the cycle recovers by itself once the commands are good again.
- ESTOP: latch the e-stop (see `EStop`). For the rules that say something upstream is broken and
  no later command can be trusted: non-finite numbers (the model, IK or the executor's own state
  is corrupt) and a TCP outside the workspace box (the plan aims the tool into the table or out of
  the space it may use; a policy that asks for that once is not trusted for the rest of the episode).

All limits come from the robot description (ssm_vla.robot.description): the URDF's joint limits and
velocities, the firmware's speed and acceleration caps and the gripper's opening. Every check fails
safe: a comparison with NaN counts as a violation, never as a pass.

How the executor is meant to feed it, at every command cycle:

- `previous_q2`, `previous_q` are the last two arm targets actually sent (a held cycle repeats the
  held target); at start, seed both with the measured joint positions (the arm at rest).
- `q` is the arm target about to be sent, `gripper` its opening (m), `tcp_position` the TCP of `q`
  by forward kinematics (`PiperKinematics.forward(q)[:3, 3]`), `dt` the command period.
- After a HOLD the arm has stopped at the held target: replan from there at rest, or the next
  command will break the velocity/acceleration rules against the held history.
- `chunk_watchdog.feed` on each action chunk, `state_watchdog.feed` on each joint state, both with
  the executor's own receive time (not the header stamp: a sender's clock must not keep a
  watchdog alive), and `check_streams(now)` every cycle.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from ssm_vla.config import ConfigError, bounded, check_bounds, from_mapping, param
from ssm_vla.interface import ARM_JOINT_NAMES
from ssm_vla.robot.description import (
    FIRMWARE_MAX_JOINT_ACCELERATION,
    FIRMWARE_MAX_JOINT_SPEED,
    RobotDescription,
    load_description,
)

# Rule names, as they appear in Violation.rule and in the executor's log.
FINITE = "finite"
JOINT_LIMITS = "joint_limits"
GRIPPER_LIMITS = "gripper_limits"
VELOCITY = "velocity"
ACCELERATION = "acceleration"
STEP = "step"
WORKSPACE = "workspace"
CHUNK_TIMEOUT = "action_chunk_timeout"
STATE_TIMEOUT = "joint_state_timeout"
TRACKING = "tracking_error"

# A trajectory timed exactly at a limit must not be rejected for the last bits of float rounding.
_ROUNDING = 1e-9


@dataclass(frozen=True)
class Violation:
    rule: str
    detail: str

    def __str__(self) -> str:
        return f"{self.rule}: {self.detail}"


class Action(enum.Enum):
    SEND = "send"
    HOLD = "hold"
    ESTOP = "estop"


# The rules whose violation latches the e-stop; every other violation holds (module docstring).
ESTOP_RULES = frozenset({FINITE, WORKSPACE})


def classify(violations: Iterable[Violation]) -> Action:
    """SEND for no violation, ESTOP if any violation is of an ESTOP_RULES rule, else HOLD."""
    rules = {v.rule for v in violations}
    if not rules:
        return Action.SEND
    return Action.ESTOP if rules & ESTOP_RULES else Action.HOLD


# --- The rules ------------------------------------------------------------------------------------


def check_finite(values, what: str) -> Violation | None:
    """NaN or Inf anywhere in `values` (a number or a sequence); `what` names them in the detail."""
    flat = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    finite = np.isfinite(flat)
    if finite.all():  # every cycle checks five of these: no Python loop when all is well
        return None
    bad = np.flatnonzero(~finite).tolist()
    return Violation(FINITE, f"{what} has non-finite value(s): " + ", ".join(f"[{i}]={flat[i]}" for i in bad))


def check_joint_limits(arm_q, description: RobotDescription, margin_rad: float, previous_q=None,
                       tolerance_rad: float = 0.0, flagged: Sequence[int] = ()) -> Violation | None:
    """Each arm joint within [lower + margin, upper - margin] of the description's limits.

    A joint already outside that band (the Piper powers on resting ON joint2's and joint3's limits, and
    its encoders may read a hair past them) may still move when it goes back towards the inside: a
    joint outside the band passes if `previous_q` was at least as far outside and it stays within the
    hard limits widened by `tolerance_rad`. Holding still there passes too; moving outwards does not.
    Joints in `flagged` (indices the firmware reports at an angle limit, whatever our limits say) obey
    the same rule towards the middle of their range: they may hold or move back in, never outwards.
    """
    q = _arm(arm_q)
    before = None if previous_q is None else _arm(previous_q)
    breaches = []
    for i, (limits, value) in enumerate(zip(description.arm, q, strict=True)):
        if i in flagged and before is not None:
            middle = (limits.lower + limits.upper) / 2
            if abs(value - middle) > abs(before[i] - middle) + _ROUNDING:
                breaches.append(f"{limits.name} moves outwards ({before[i]:.4f} -> {value:.4f} rad) while the "
                                "firmware flags it at an angle limit")
                continue
        if limits.contains(value, margin_rad):
            continue
        if before is not None and _returning(limits, value, before[i], margin_rad, tolerance_rad):
            continue
        breaches.append(
            f"{limits.name} {value:.4f} rad outside"
            f" [{limits.lower + margin_rad:.4f}, {limits.upper - margin_rad:.4f}]"
            f" (limit {limits.lower:g}..{limits.upper:g} with {margin_rad:g} margin)"
        )
    return Violation(JOINT_LIMITS, "; ".join(breaches)) if breaches else None


def _outside(limits, value: float, margin_rad: float) -> float:
    return max(limits.lower + margin_rad - value, value - (limits.upper - margin_rad), 0.0)


def _returning(limits, value: float, before: float, margin_rad: float, tolerance_rad: float) -> bool:
    """`value` is no further outside the margin band than `before`, and within the widened hard limits."""
    within_hard = limits.lower - tolerance_rad <= value <= limits.upper + tolerance_rad
    return within_hard and _outside(limits, value, margin_rad) <= _outside(limits, before, margin_rad)


def check_gripper(opening: float, description: RobotDescription) -> Violation | None:
    """Gripper opening within [0, the description's maximum opening] (metres)."""
    top = description.gripper_max_opening
    if 0.0 <= opening <= top:
        return None
    return Violation(GRIPPER_LIMITS, f"gripper opening {opening:.4f} m outside [0.0000, {top:.4f}]")


def check_velocity(previous_q, q, dt: float, description: RobotDescription, scale: float = 1.0) -> Violation | None:
    """Implied joint speed |q - previous_q| / dt within min(URDF velocity, firmware cap) * scale."""
    _check_dt(dt)
    speeds = np.abs(_arm(q) - _arm(previous_q)) / dt
    breaches = []
    for limits, speed in zip(description.arm, speeds, strict=True):
        limit = description.max_speed(limits.name) * scale
        if not speed <= limit * (1.0 + _ROUNDING):
            breaches.append(
                f"{limits.name} {speed:.4f} rad/s over {limit:.4f} rad/s"
                f" (min(URDF {limits.velocity:g}, firmware {FIRMWARE_MAX_JOINT_SPEED:g}) x {scale:g})"
            )
    return Violation(VELOCITY, "; ".join(breaches)) if breaches else None


def check_acceleration(
    q_prev2,
    q_prev,
    q,
    dt: float,
    limit: float = FIRMWARE_MAX_JOINT_ACCELERATION,
    names: Sequence[str] = ARM_JOINT_NAMES,
) -> Violation | None:
    """Implied joint acceleration |q - 2 q_prev + q_prev2| / dt^2 within `limit` (rad/s^2)."""
    _check_dt(dt)
    accelerations = np.abs(_arm(q) - 2.0 * _arm(q_prev) + _arm(q_prev2)) / dt**2
    breaches = [
        f"{name} {acceleration:.4f} rad/s^2 over {limit:.4f} rad/s^2"
        for name, acceleration in zip(names, accelerations, strict=True)
        if not acceleration <= limit * (1.0 + _ROUNDING)
    ]
    return Violation(ACCELERATION, "; ".join(breaches)) if breaches else None


def check_step(previous_q, q, max_step_rad: float, names: Sequence[str] = ARM_JOINT_NAMES) -> Violation | None:
    """Per-command joint change within max_step_rad: a backstop against jumps (an IK branch flip, a
    bad previous state) that holds even when dt, and so the velocity check, is misconfigured."""
    steps = np.abs(_arm(q) - _arm(previous_q))
    breaches = [
        f"{name} moves {step:.4f} rad in one command, over {max_step_rad:.4f} rad"
        for name, step in zip(names, steps, strict=True)
        if not step <= max_step_rad * (1.0 + _ROUNDING)
    ]
    return Violation(STEP, "; ".join(breaches)) if breaches else None


def check_tracking(measured_q, commanded_q, max_error_rad: float,
                   names: Sequence[str] = ARM_JOINT_NAMES) -> Violation | None:
    """The measured arm within max_error_rad of the last command: otherwise something else moved it
    (a hand, a collision, the driver's own e-stop, a simulator reset) and the plan no longer fits."""
    errors = np.abs(_arm(measured_q) - _arm(commanded_q))
    breaches = [f"{name} is {error:.3f} rad from its command (limit {max_error_rad:.3f})"
                for name, error in zip(names, errors, strict=True) if not error <= max_error_rad]
    return Violation(TRACKING, "; ".join(breaches)) if breaches else None


@dataclass(frozen=True)
class WorkspaceBox:
    """Where the TCP may go, in base_link (metres). base_link sits on the table plane (z = 0).

    The default suits the Piper on a table: in front of the base (x), to either side (y), under a
    safe height (z_max). z_min = 0.02 keeps the fingertips off the table: the TCP sits between the
    finger pads, 0.02 m short of the fingertips, so with the tool pointing straight down (how the
    scripted experts grasp) a TCP at z_min puts the fingertips on the table plane, never below it.
    The experts grasp no lower than 0.022 (2 mm of clearance), so demonstrations stay inside. A
    strongly tilted tool can bring a finger corner up to ~2.5 mm lower than that; a setup that
    grasps tilted should raise z_min. The box bounds the TCP only: it is not collision checking.
    """

    x: tuple[float, float] = param((0.05, 0.55), "TCP x range (m, base_link): chunks are kept inside it.")
    y: tuple[float, float] = param((-0.45, 0.45), "TCP y range (m, base_link): chunks are kept inside it.")
    z_min: float = param(0.02, "Lowest TCP z (m, base_link): the table plane plus the fingertips.")  # see above
    z_max: float = param(0.55, "Highest TCP z (m, base_link).")

    def __post_init__(self) -> None:
        for axis, bounds in (("x", self.x), ("y", self.y), ("z", (self.z_min, self.z_max))):
            if len(bounds) != 2 or not bounds[0] < bounds[1]:
                raise ConfigError(f"workspace {axis}: expected (min, max) with min < max, got {bounds}")

    def bounds(self) -> dict[str, tuple[float, float]]:
        return {"x": tuple(self.x), "y": tuple(self.y), "z": (self.z_min, self.z_max)}


def check_workspace(tcp_position, box: WorkspaceBox, tolerance_m: float = 0.0) -> Violation | None:
    """The TCP position (x, y, z in base_link) inside the workspace box, bounds included, or at most tolerance_m
    outside it."""
    position = np.asarray(tcp_position, dtype=float)
    if position.shape != (3,):
        raise ValueError(f"tcp_position must be (x, y, z), got shape {position.shape}")
    beyond = f" by more than {tolerance_m:g} m" if tolerance_m else ""
    breaches = [
        f"tcp {axis} {value:.4f} m outside [{low:.4f}, {high:.4f}]{beyond}"
        for (axis, (low, high)), value in zip(box.bounds().items(), position, strict=True)
        if not low - tolerance_m <= value <= high + tolerance_m
    ]
    return Violation(WORKSPACE, "; ".join(breaches)) if breaches else None


# --- Watchdog and e-stop --------------------------------------------------------------------------


class Watchdog:
    """Expires when nothing was fed for longer than `timeout_s`. Times are passed in; no clock inside.

    Boundary: an age of exactly timeout_s is still alive; expired means age > timeout_s (the same
    convention as StreamMonitor.is_stale). Never fed counts as expired.
    """

    def __init__(self, name: str, timeout_s: float):
        if not timeout_s > 0:
            raise ValueError(f"{name} watchdog: timeout must be > 0 s, got {timeout_s}")
        self.name = name
        self.timeout_s = timeout_s
        self._last: float | None = None

    def feed(self, stamp_s: float) -> None:
        """Record an arrival; an older stamp than one already fed does not move the watchdog back."""
        self._last = stamp_s if self._last is None else max(self._last, stamp_s)

    def reset(self) -> None:
        """Forget every arrival (a new episode): expired until fed again."""
        self._last = None

    def age(self, now_s: float) -> float | None:
        """Seconds since the last arrival (0 if it is stamped after now); None if never fed."""
        return None if self._last is None else max(0.0, now_s - self._last)

    def expired(self, now_s: float) -> bool:
        age = self.age(now_s)
        return age is None or age > self.timeout_s

    def check(self, now_s: float) -> Violation | None:
        """The watchdog as a rule, named f"{name}_timeout"."""
        age = self.age(now_s)
        rule = f"{self.name}_timeout"
        if age is None:
            return Violation(rule, f"no {self.name} received yet")
        if age > self.timeout_s:
            return Violation(rule, f"no {self.name} for {age:.3f} s (timeout {self.timeout_s:.3f} s)")
        return None


# The executor's release_estop answer when an e-stop was latched, followed by its reason: a sim harness that
# releases it between episodes reads from it what stopped the arm (`latched_reason`).
RELEASED_LATCHED = "e-stop released (the arm holds until a new chunk or go_home); it was latched by: "


def latched_reason(release_message: str) -> str | None:
    """The e-stop's reason from a release_estop answer, or None when none was latched."""
    return release_message[len(RELEASED_LATCHED):] if release_message.startswith(RELEASED_LATCHED) else None


class EStop:
    """A latching e-stop: once triggered it stays active until release() is called.

    Nothing here releases it on its own, and release() does not check that the cause has gone:
    releasing while the cause persists is the caller's decision. The executor releases only on an
    explicit service call from an operator, never by itself.
    """

    def __init__(self) -> None:
        self._reason: str | None = None

    @property
    def active(self) -> bool:
        return self._reason is not None

    @property
    def reason(self) -> str | None:
        """Why it was triggered (the first trigger: later ones are consequences); None when released."""
        return self._reason

    def trigger(self, reason: str) -> None:
        if self._reason is None:
            self._reason = reason or "e-stop triggered"

    def release(self) -> None:
        self._reason = None


# --- Configuration and composition ----------------------------------------------------------------


@dataclass(frozen=True)
class SafetyConfig:
    """The safety layer's settings; load with `SafetyConfig.from_mapping` (unknown keys are errors)."""

    joint_margin_rad: float = bounded(0.02, 0.0, 0.5, "Commands stay this far (rad) inside the joint limits.")
    # How far past a hard limit a measured joint may read and still be moved back in (the power-on rest
    # pose sits on joint2's and joint3's limits; encoders report 0.001 degree steps, contact pushes a little).
    limit_tolerance_rad: float = bounded(
        0.01, 0.0, 0.2, "A joint measured within the margin, or up to this far (rad) past a limit (the power-on rest "
        "pose), may move back inside; never further out.")
    # Fraction of min(URDF, firmware) speed allowed; the planner plans below it.
    velocity_scale: float = bounded(1.0, 0.01, 1.0, "Fraction of the firmware/URDF joint speed limits.")
    # At the driver's 200 Hz the firmware's 3 rad/s moves a joint 0.015 rad per command: 0.05 rad
    # leaves room for a slower command rate and still catches any IK branch flip.
    max_step_rad: float = bounded(0.05, 0.001, 0.5, "Largest joint change (rad) allowed in one 5 ms command.")
    # Tracking lags a command by well under 0.05 rad at full speed; four times that is not lag.
    max_tracking_error_rad: float = bounded(
        0.2, 0.01, 1.0, "Measured arm this far (rad) from its command: moved by something else; hold where it is.")
    workspace: WorkspaceBox = field(default_factory=WorkspaceBox)
    # How far outside the box a command's TCP may pass before the e-stop latches. A chunk's rows must be inside the
    # box itself (it is refused otherwise); a jerk-limited stop begun while the arm descends to a grasp carries the
    # TCP a little past its last row (0.1 mm under z_min in the fault runs), and an e-stop there ended the episode
    # with a stop in one command.
    workspace_tolerance_m: float = bounded(
        0.003, 0.0, 0.05, "A command's TCP may pass this far (m) outside the workspace (a stop's overshoot) before "
        "the e-stop latches; a chunk's rows must be inside it.")
    chunk_timeout_s: float = bounded(0.5, 0.01, 60.0, "Hold when the newest chunk arrived longer ago than this (s).")
    # joint states: 10 driver cycles at 200 Hz
    state_timeout_s: float = bounded(0.05, 0.005, 5.0,
                                     "Send nothing when the newest joint state is older than this (s).")
    dry_run: bool = param(False, "Compute and publish everything except the joint command.")

    def __post_init__(self) -> None:
        check_bounds(self, "safety")

    @classmethod
    def from_mapping(cls, data, where: str = "safety") -> SafetyConfig:
        return from_mapping(cls, data, where)


class SafetyLayer:
    """All rules for one command cycle, the two stream watchdogs and the e-stop they can latch."""

    def __init__(self, config: SafetyConfig | None = None, description: RobotDescription | None = None):
        self.config = config or SafetyConfig()
        self.description = description or load_description()
        self.estop = EStop()
        self.chunk_watchdog = Watchdog("action_chunk", self.config.chunk_timeout_s)
        self.state_watchdog = Watchdog("joint_state", self.config.state_timeout_s)
        # The bounds every rule checks, as arrays, for the one-pass test of a command that breaks none.
        config, arm = self.config, self.description.arm
        self._band_low = np.array([j.lower + config.joint_margin_rad for j in arm])
        self._band_high = np.array([j.upper - config.joint_margin_rad for j in arm])
        self._speed_limit = np.array([self.description.max_speed(j.name) for j in arm]) * config.velocity_scale
        low, high = (np.array(side) for side in zip(*config.workspace.bounds().values()))
        self._box_low, self._box_high = low - config.workspace_tolerance_m, high + config.workspace_tolerance_m

    @property
    def sends_commands(self) -> bool:
        """False in dry run: everything is computed and published except the joint command."""
        return not self.config.dry_run

    def check_command(self, previous_q2, previous_q, q, gripper: float, dt: float, tcp_position,
                      flagged: Sequence[int] = ()) -> list[Violation]:
        """Every rule the command (q, gripper) breaks; an empty list means it is safe to send.

        `flagged`: arm joints the firmware reports at an angle limit (see check_joint_limits).

        previous_q2 may be None (no history yet): the acceleration rule is then skipped. Non-finite
        inputs return only the `finite` violations: no other rule can judge NaN, and `finite`
        latches the e-stop anyway.

        Nearly every cycle breaks nothing, so one vectorised pass tests all the rules at once first; only a
        command it cannot clear goes through the per-rule checks (`check_each_rule`), which say what is wrong.
        The pass is conservative (it clears a subset of what the rules accept: never a command they refuse),
        so the verdicts are the same (tests/test_safety_fast_path.py checks that on random commands).
        """
        if self._clears(previous_q2, previous_q, q, gripper, dt, tcp_position, flagged):
            return []
        return self.check_each_rule(previous_q2, previous_q, q, gripper, dt, tcp_position, flagged)

    def _clears(self, previous_q2, previous_q, q, gripper: float, dt: float, tcp_position,
                flagged: Sequence[int]) -> bool:
        """True when the command certainly breaks no rule. Each bound is the rule's own without its rounding
        allowance, so float rounding can only make this pass refuse to clear (comparisons with NaN are False)."""
        if flagged or previous_q2 is None or not (math.isfinite(dt) and dt > 0):
            return False
        try:
            q, before, before2, tcp = (np.asarray(v, dtype=float) for v in (q, previous_q, previous_q2, tcp_position))
            gripper = float(gripper)
        except (TypeError, ValueError):  # not numbers: the per-rule checks raise the error that names them
            return False
        if not q.shape == before.shape == before2.shape == self._band_low.shape or tcp.shape != (3,):
            return False  # the per-rule checks raise the error that names the shape
        if not 0.0 <= gripper <= self.description.gripper_max_opening:
            return False
        # One margin per bound, all in one array: a - b >= 0 exactly when a >= b (IEEE subtraction keeps the sign),
        # and a NaN anywhere makes the minimum NaN, which is not >= 0. One reduction instead of a dozen.
        margins = np.concatenate((
            q - self._band_low, self._band_high - q,
            np.minimum(self._speed_limit * dt, self.config.max_step_rad) - np.abs(q - before),
            FIRMWARE_MAX_JOINT_ACCELERATION * dt**2 - np.abs(q - 2.0 * before + before2),
            tcp - self._box_low, self._box_high - tcp,
        ))
        return bool(margins.min() >= 0.0)

    def check_each_rule(self, previous_q2, previous_q, q, gripper: float, dt: float, tcp_position,
                        flagged: Sequence[int] = ()) -> list[Violation]:
        """`check_command` rule by rule: every violation, with the detail that names the joint and the limit."""
        inputs = {
            "arm command": q,
            "gripper command": gripper,
            "tcp position": tcp_position,
            "previous arm command": previous_q,
        }
        if previous_q2 is not None:
            inputs["arm command before previous"] = previous_q2
        not_finite = [v for v in (check_finite(values, what) for what, values in inputs.items()) if v is not None]
        if not_finite:
            return not_finite
        config, description = self.config, self.description
        results = [
            check_joint_limits(q, description, config.joint_margin_rad, previous_q, config.limit_tolerance_rad,
                               flagged),
            check_gripper(float(gripper), description),
            check_velocity(previous_q, q, dt, description, config.velocity_scale),
            None if previous_q2 is None else check_acceleration(previous_q2, previous_q, q, dt),
            check_step(previous_q, q, config.max_step_rad),
            check_workspace(tcp_position, config.workspace, config.workspace_tolerance_m),
        ]
        return [v for v in results if v is not None]

    def check_streams(self, now_s: float) -> list[Violation]:
        """Stale action chunks and stale joint states, as violations (both HOLD)."""
        return [v for v in (self.chunk_watchdog.check(now_s), self.state_watchdog.check(now_s)) if v is not None]

    def respond(self, violations: Iterable[Violation]) -> Action:
        """What to do with this cycle's violations; latches the e-stop for an ESTOP one.

        While the e-stop is active the answer is ESTOP whatever the violations, until
        `estop.release()`.
        """
        violations = list(violations)
        action = classify(violations)
        if action is Action.ESTOP:
            self.estop.trigger("; ".join(str(v) for v in violations if v.rule in ESTOP_RULES))
        return Action.ESTOP if self.estop.active else action


def _arm(values) -> np.ndarray:
    q = np.asarray(values, dtype=float)
    if q.shape != (len(ARM_JOINT_NAMES),):
        raise ValueError(f"arm joint positions must have {len(ARM_JOINT_NAMES)} entries, got shape {q.shape}")
    return q


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite period > 0 s, got {dt}")
