"""The executor's logic, one 200 Hz cycle at a time, with no ROS in it.

Inputs: measured joint states and action chunks, each with the time they arrived. Output of every
cycle: the joint target to send (or nothing) and why. Between the two: chunk planning (IK), chunk
aggregation, a Ruckig trajectory within the Piper's limits, and the safety layer, which has the last
word. Holds decelerate within the jerk limits; without fresh joint states nothing is sent at all,
because a command computed from a stale state is a guess.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from ssm_vla.config import bounded, check_bounds, param
from ssm_vla.robot.description import HOME_ARM_POSITIONS, RobotDescription, load_description
from ssm_vla.robot.kinematics import PiperKinematics

from ssm_vla_policy.execution.aggregation import AGGREGATION_MODES, ChunkAggregator
from ssm_vla_policy.execution.chunks import (
    Chunk,
    ChunkRejected,
    PlannedChunk,
    TOOL_ORIENTATIONS,
    ReachTolerance,
    check_timing,
    plan_chunk,
    unpack,
)
from ssm_vla_policy.execution.firmware_status import ArmStatus, Severity, Verdict, assess
from ssm_vla_policy.execution.safety import (
    Action,
    SafetyConfig,
    SafetyLayer,
    Violation,
    check_tracking,
    check_workspace,
)
from ssm_vla_policy.execution.trajectory import (
    CONTROL_PERIOD_S,
    MotionLimits,
    StreamingTrajectory,
    TrajectoryError,
)

HOME_DURATION_S = 4.0  # go-home move: slow, one waypoint
# Contact pushes a joint a little past a limit (the sim does, by hundredths of a radian); this far past, the
# value is a corrupt message or a broken encoder, not where the arm is.
IMPLAUSIBLE_BEYOND_LIMIT_RAD = 0.5
IMPLAUSIBLE_BEYOND_GRIPPER_M = 0.02
SLOWEST_COMMAND_PERIOD_S = 0.05  # 20 Hz: slower, a 10 Hz chunk's rows are no longer followed
# A restart resumes from the last command while the measured arm is this close to it on every joint (it is where
# the stream left it); farther, something else moved it (a sim reset, a push) and the restart holds where it is.
# Tracking lag in the sim is a few mrad at full speed; the tracking-error hold trips at 0.2 rad.
RESUME_AT_COMMAND_WITHIN_RAD = 0.05
GRIPPER_MOVED_M = 0.005  # after a jump in the driver's stamps, a gripper this far from its command was moved


class State(enum.Enum):
    WAITING_FOR_STATE = "waiting for joint states"
    IDLE = "idle: holding, no chunk"
    TRACKING = "tracking a chunk"
    HOLDING = "holding"
    HOMING = "going home"
    ESTOP = "e-stop"
    NO_STATE = "joint states stale: sending nothing"


@dataclass(frozen=True)
class ExecutorConfig:
    aggregation: str = param("replace", "How overlapping chunks combine (execution/aggregation.py).",
                             choices=AGGREGATION_MODES)
    first_k: int = bounded(5, 1, 1000, "first_k: rows executed before replanning.")
    ensemble_decay: float = bounded(0.01, 0.0, 10.0, "temporal_ensemble: weight decay per control period (ACT's m).")
    max_chunk_age_s: float = bounded(1.0, 0.001, 60.0,
                                     "Refuse chunks whose observation is older than this on arrival (s).")
    max_chunk_future_s: float = 0.05  # clocks disagree a little; more than this is a bug
    # A policy's row a hair past what the joints reach (measured in A evaluations: residuals of median 1.0 mm and
    # 0.3 deg, IK's own tolerance being 0.5 mm and 0.29 deg) refused the whole chunk, and the arm then held until the
    # watchdog. 3 mm is the workspace check's own allowance; 1 deg moves a fingertip 10 cm out 1.7 mm.
    ik_reach_position_m: float = bounded(
        0.003, 0.0, 0.02, "A chunk row IK cannot meet exactly is followed at the nearest reachable pose when that "
        "is within this distance (m) of it, and within ik_reach_rotation_rad; else the chunk is refused.")
    ik_reach_rotation_rad: float = bounded(
        0.0175, 0.0, 0.1, "The same for the tool's orientation (rad): how far from a row's the nearest reachable "
        "pose may be turned.")
    tool_orientation: str = param(
        "free", "free: follow each row's tool orientation; top_down: keep the tool pointing straight down (each "
        "row's nearest top-down orientation, its heading kept), for a cell whose tasks all grasp from above. "
        "Joint-space chunks are followed as they are.", choices=TOOL_ORIENTATIONS)
    driver_target_wait_s: float = bounded(
        0.5, 0.0, 5.0, "A new executor waits this long (s) for the driver's held target (joint_ctrl) before its "
        "first command, and starts from that target while the arm is at it: a gripper closed on an object then "
        "keeps its grip. Without it, it starts from the measured arm (0: do not wait).")
    velocity_scale: float = 1.0  # of the firmware/URDF speed limits
    acceleration_scale: float = 1.0
    # Seconds between commands: the driver's 200 Hz, or slower for a driver that cannot take that many.
    command_period_s: float = CONTROL_PERIOD_S
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        check_bounds(self, "executor")
        if not 0 < self.command_period_s <= SLOWEST_COMMAND_PERIOD_S:
            raise ValueError(f"command_period_s must be in (0, {SLOWEST_COMMAND_PERIOD_S}] s (at least "
                             f"{1 / SLOWEST_COMMAND_PERIOD_S:g} Hz), got {self.command_period_s}")


@dataclass
class CycleResult:
    state: State
    command: np.ndarray | None  # joint1..6 rad + gripper m to send; None: send nothing
    violations: list[Violation] = field(default_factory=list)
    reason: str = ""


@dataclass
class Counters:
    chunks_accepted: int = 0
    chunks_rejected: int = 0
    holds: int = 0
    watchdog_trips: int = 0
    # Holds because the last chunk ran out before the next one came: the policy was late.
    late_chunk_holds: int = 0
    # Rows IK could not meet exactly, followed at the nearest reachable pose (ExecutorConfig.ik_reach_*).
    rows_at_nearest_pose: int = 0
    by_rule: dict[str, int] = field(default_factory=dict)
    last_rejection: str = ""


class ExecutorCore:
    def __init__(self, config: ExecutorConfig | None = None, description: RobotDescription | None = None,
                 kinematics: PiperKinematics | None = None):
        self.config = config or ExecutorConfig()
        self.description = description or load_description()
        self.kinematics = kinematics or PiperKinematics(self.description)
        self.limits = MotionLimits.for_piper(self.description, velocity_scale=self.config.velocity_scale,
                                             acceleration_scale=self.config.acceleration_scale)
        self.safety = SafetyLayer(self.config.safety, self.description)
        self.period_s = self.config.command_period_s
        fastest_step = float(np.max(self.limits.max_velocity[:6])) * self.period_s
        if self.config.safety.max_step_rad < fastest_step:
            # Every command at full speed would then trip the jump backstop and hold.
            raise ValueError(f"max_step_rad {self.config.safety.max_step_rad:g} is below one command's motion "
                             f"at full speed ({fastest_step:.4f} rad in {self.period_s:g} s): raise it or the rate")
        self.trajectory = StreamingTrajectory(self.limits, self.period_s)
        self._reach = ReachTolerance(self.config.ik_reach_position_m, self.config.ik_reach_rotation_rad)
        self.aggregator: ChunkAggregator | None = None
        self.counters = Counters()
        self.state = State.WAITING_FOR_STATE
        self.planned: PlannedChunk | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=400)  # 2 s of measured states
        self._last_stamp_s: float | None = None  # the driver's stamp of the newest state, when it has one
        self._sent: deque[np.ndarray] = deque(maxlen=2)  # the last two commands, for the safety rules
        self._needs_reset = True
        self._stamps_jumped = False  # states went missing by the driver's own stamps (a reset, a driver stall)
        self._last_sent_s = float("-inf")  # when the last command was made
        self._restarted_s = float("-inf")  # when the executor last started again from the measured arm
        self._driver_target: np.ndarray | None = None  # what the driver holds (its joint_ctrl), once heard
        self._first_state_s: float | None = None  # when this executor first heard the arm
        self.started_from = ""  # where the newest restart began: "the last command", "the driver's held target", ...
        self.firmware = Verdict(Severity.OK, "")  # the newest arm_status verdict

    # -- inputs -------------------------------------------------------------------------------
    def on_joint_state(self, now_s: float, positions: np.ndarray, measured_at_s: float | None = None) -> str | None:
        """A measured state arriving at now_s; measured_at_s: the driver's stamp of it, if it has one.

        Returns why the state was ignored (then it counts as no state: the watchdog is not fed), or None."""
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (7,) or not np.all(np.isfinite(positions)):
            return f"joint state of shape {positions.shape} with NaN/Inf positions: ignored"
        implausible = self._implausible(positions)
        if implausible:
            return implausible
        # States went missing when the driver's stamps have a gap. Arrival times have one too when only this process
        # was held up (the states then come in a burst, none lost): that is the watchdog's business, not a reason
        # to drop the plan and stop a moving arm in one command.
        by_stamps = measured_at_s is not None and self._last_stamp_s is not None
        if by_stamps:
            gap = measured_at_s - self._last_stamp_s
        else:
            gap = now_s - self._history[-1][0] if self._history else 0.0
        if measured_at_s is not None:
            self._last_stamp_s = measured_at_s
        if self._history and gap > self.config.safety.state_timeout_s:
            # States went missing (a driver stall, a sim reset): whatever was planned from the old ones is
            # void. The next cycle stops the arm from where the stream is, or holds where a jump took it.
            self._needs_reset = True
            self._stamps_jumped = self._stamps_jumped or by_stamps
            self._drop_chunks()
        self._history.append((now_s, positions))
        if self._first_state_s is None:
            self._first_state_s = now_s
        self.safety.state_watchdog.feed(now_s)
        return None

    def on_driver_target(self, positions: np.ndarray) -> str | None:
        """The target the driver holds (its joint_ctrl read-back). A new executor starts from it, so that it does
        not loosen a grip it never commanded: a closed gripper measures its object's width. Returns why it was
        ignored, or None."""
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (7,) or not np.all(np.isfinite(positions)):
            return f"driver target of shape {positions.shape} with NaN/Inf positions: ignored"
        implausible = self._implausible(positions)
        if implausible:
            return implausible.replace("joint state", "driver target")
        self._driver_target = positions
        return None

    def _implausible(self, positions: np.ndarray) -> str | None:
        """Why positions cannot be a measurement of this arm (None: they can). A hold starts from the measured
        arm clamped into its limits: a corrupt 1e30 rad would have sent a joint to its limit in one command."""
        for i, limits in enumerate(self.description.arm):
            if not limits.lower - IMPLAUSIBLE_BEYOND_LIMIT_RAD <= positions[i] <= limits.upper + \
                    IMPLAUSIBLE_BEYOND_LIMIT_RAD:
                return (f"joint state position of joint{i + 1} {positions[i]:g} rad is more than "
                        f"{IMPLAUSIBLE_BEYOND_LIMIT_RAD:g} rad outside its limits [{limits.lower}, {limits.upper}]: "
                        "not a measurement of this arm; ignored")
        top = self.description.gripper_max_opening
        if not -IMPLAUSIBLE_BEYOND_GRIPPER_M <= positions[6] <= top + IMPLAUSIBLE_BEYOND_GRIPPER_M:
            return (f"joint state gripper position {positions[6]:g} m is outside [0, {top}] by more than "
                    f"{IMPLAUSIBLE_BEYOND_GRIPPER_M:g} m: not a measurement of this arm; ignored")
        return None

    def on_arm_status(self, status: ArmStatus) -> Verdict:
        """The firmware's own status: an e-stop finding latches the e-stop, a hold finding holds while it lasts,
        and joints flagged at an angle limit may only move back in (firmware_status.py)."""
        verdict = assess(status)
        if verdict.severity is Severity.ESTOP:
            self.safety.estop.trigger(f"firmware: {verdict.reason}")
        self.firmware = verdict
        return verdict

    def measured(self) -> np.ndarray | None:
        return self._history[-1][1] if self._history else None

    def on_chunk(self, now_s: float, chunk: Chunk) -> str | None:
        """Plan and queue a chunk; return the reason it was refused, or None."""
        try:
            if self.safety.estop.active:
                raise ChunkRejected(f"e-stop active ({self.safety.estop.reason}): release it first")
            if self.firmware.severity is Severity.HOLD:
                raise ChunkRejected(f"firmware: {self.firmware.reason}: holding until it clears")
            # What is wrong with the chunk itself (space, shape, NaN) before when it came: a malformed chunk is
            # refused by name even when it is also late, so its log line points at the sender's bug.
            unpack(chunk)
            measured = self._state_at(chunk.stamp_s)
            if measured is None:
                raise ChunkRejected("no joint state yet")
            if chunk.stamp_s < self._restarted_s - 1e-9:
                raise ChunkRejected(f"computed from an observation at {chunk.stamp_s:.3f} s, before the executor "
                                    f"started again from the measured arm at {self._restarted_s:.3f} s")
            check_timing(chunk, now_s, self.config.max_chunk_age_s, self.config.max_chunk_future_s)
            box = self.config.safety.workspace
            planned = plan_chunk(chunk, measured[:6], self.kinematics, self.limits.max_velocity,
                                 self.description.gripper_max_opening,
                                 lambda p: (v := check_workspace(p, box)) and v.detail, self._reach,
                                 self.config.tool_orientation)
        except ChunkRejected as exc:
            self.counters.chunks_rejected += 1
            self.counters.last_rejection = str(exc)
            return str(exc)
        if self.aggregator is None or self.aggregator.control_period_s != chunk.period_s:
            self.aggregator = ChunkAggregator(self.config.aggregation, chunk.period_s,
                                              self.config.ensemble_decay, self.config.first_k)
        # Row i is the target one period after row i-1; row 0 one period after the observation.
        self.aggregator.add(chunk.stamp_s + chunk.period_s, planned.targets, chunk.period_s)
        self.safety.chunk_watchdog.feed(now_s)
        self.planned = planned
        self.counters.chunks_accepted += 1
        self.counters.rows_at_nearest_pose += planned.near_rows
        self._follow(now_s)
        self.state = State.TRACKING
        return None

    def estop(self, reason: str) -> None:
        self.safety.estop.trigger(reason)

    def release_estop(self) -> None:
        self.safety.estop.release()

    def go_home(self, now_s: float) -> None:
        """A slow move to the home posture (also how to recover after an e-stop is released)."""
        self._drop_chunks()
        target = np.array([*HOME_ARM_POSITIONS, self.measured()[6] if self.measured() is not None else 0.0])
        self.trajectory.set_waypoints([HOME_DURATION_S], target[None, :])
        self.state = State.HOMING

    # -- the cycle ----------------------------------------------------------------------------
    def cycle(self, now_s: float) -> CycleResult:
        reason = ""
        noted: list[Violation] = []  # handled here (not by the command rules), reported with the result
        measured = self.measured()
        if measured is None:
            return CycleResult(State.WAITING_FOR_STATE, None, reason="no joint state received yet")
        if not self._sent and self._driver_target is None and \
                now_s - self._first_state_s < self.config.driver_target_wait_s - 1e-9:
            return CycleResult(State.WAITING_FOR_STATE, None, reason="waiting for the driver's held target")
        stale = self.safety.state_watchdog.check(now_s)
        if stale is not None:
            self._count([stale])
            self._needs_reset = True  # when states return, start again from where the arm really is
            self._drop_chunks()
            self.state = State.NO_STATE
            return CycleResult(State.NO_STATE, None, [stale], stale.detail)
        stamps_jumped, self._stamps_jumped = self._stamps_jumped, False
        if not self._needs_reset:
            drift = check_tracking(measured[:6], self._sent[-1][:6], self.config.safety.max_tracking_error_rad)
            if drift is not None:  # moved by something else: plan again from where the arm is, and hold
                self._count([drift])
                self._drop_chunks()
                self._needs_reset = True
                self.counters.holds += 1
                reason = drift.detail
                noted.append(drift)
        if self._needs_reset:
            self._needs_reset = False
            self._restarted_s = now_s
            recent = now_s - self._last_sent_s <= self.config.safety.state_timeout_s
            # after a jump in stamps the gripper may have been moved too (a reset opens it): then not "still there"
            if recent and self._at_last_command(measured, with_gripper=stamps_jumped):
                # The stream stopped for a moment at most and the arm is where it left it: stop from the stream's
                # own motion within the jerk limits. Starting over at rest would stop a moving arm in one command.
                self._stop(State.HOLDING)
                reason = reason or "joint states went missing: stopping, then starting again from here"
            else:
                # At rest where the arm is (or at the last command, while it is still there), never outside its
                # limits: contact can push a joint past one (the sim does), and a hold there would be refused
                # by the driver on every cycle.
                # After a jump in the driver's stamps (a reset, a stall) the arm may have been moved meanwhile,
                # gripper included: start at the measurement. Resuming at the last command there would also make
                # a lock-step run depend on whether this executor had sent one before the reset.
                if stamps_jumped:
                    start, self.started_from = self._within_limits(measured), "the measured arm"
                else:
                    start = self._resume_point(measured)
                self.trajectory.reset(start)
                self._sent.clear()
                self._sent.extend([start.copy(), start.copy()])
                self.state = State.HOLDING if reason else State.IDLE

        if self.safety.estop.active:
            self._stop(State.ESTOP)
            reason = f"e-stop: {self.safety.estop.reason}"
        elif self.firmware.severity is Severity.HOLD:
            self._stop(State.HOLDING)
            reason = f"firmware: {self.firmware.reason}"
        elif self.state == State.TRACKING:
            chunk_stale = self.safety.chunk_watchdog.check(now_s)
            if chunk_stale is not None or self.aggregator is None or self.aggregator.expired(now_s):
                self.counters.watchdog_trips += chunk_stale is not None
                self.counters.late_chunk_holds += chunk_stale is None and self.aggregator is not None
                self._stop(State.HOLDING)
                reason = chunk_stale.detail if chunk_stale else "chunk finished"
                if chunk_stale:
                    self._count([chunk_stale])
            else:
                # Every cycle: first_k switches chunks and ensembles change as old chunks end.
                self._follow(now_s)
        try:
            sample = self.trajectory.step()
        except TrajectoryError as exc:
            self._stop(State.HOLDING)
            sample = self.trajectory.step()
            reason = f"trajectory error, holding: {exc}"
        command = np.asarray(sample.position, dtype=float)
        # Ruckig passes through waypoints with velocity, so the opening may overshoot a target at
        # the gripper's end stop by a fraction of a millimetre; the stop is where the fingers end up.
        command[6] = min(max(command[6], 0.0), self.description.gripper_max_opening)
        if self.state == State.HOMING and sample.finished:
            self.state = State.IDLE
        violations = self.safety.check_command(self._sent[0][:6], self._sent[1][:6], command[:6], command[6],
                                               self.period_s, self.kinematics.forward(command[:6])[:3, 3],
                                               self.firmware.limited_joints)
        action = self.safety.respond(violations)
        if action is not Action.SEND:
            self._count(violations)
            held = self._within_limits(self._sent[1])
            self.trajectory.reset(held)  # replan from the held target, at rest
            self._drop_chunks()
            self.state = State.ESTOP if action is Action.ESTOP else State.HOLDING
            command = held
            reason = "; ".join(str(v) for v in violations) or reason
        self._sent.append(command.copy())
        self._last_sent_s = now_s
        return CycleResult(self.state, command if self.safety.sends_commands else None, noted + violations, reason)

    # -- helpers ------------------------------------------------------------------------------
    def _within_limits(self, target: np.ndarray) -> np.ndarray:
        """`target` with each arm joint moved inside its hard limits, the gripper into its range.

        A hold is where the arm is: a joint between the margin and the limit (the power-on rest pose)
        stays there, and motion may bring it back in; one that contact pushed past the limit is held at
        the limit, since the driver refuses a target beyond it on every cycle.
        """
        out = np.array(target, dtype=float)
        for i, limits in enumerate(self.description.arm):
            out[i] = min(max(out[i], limits.lower), limits.upper)
        out[6] = min(max(out[6], 0.0), self.description.gripper_max_opening)
        return out

    def _at_last_command(self, measured: np.ndarray, with_gripper: bool = False) -> bool:
        last = self._last_command()
        if last is None or float(np.max(np.abs(measured[:6] - last[:6]))) > RESUME_AT_COMMAND_WITHIN_RAD:
            return False
        return not with_gripper or abs(measured[6] - last[6]) <= GRIPPER_MOVED_M

    def _last_command(self) -> np.ndarray | None:
        """This executor's last command; before its first, the target the driver holds (if it said)."""
        return self._sent[-1] if self._sent else self._driver_target

    def _resume_point(self, measured: np.ndarray) -> np.ndarray:
        """Where a restart holds, at rest: the last command while the arm is still there, so the stream does not
        jump and the gripper keeps its grip (a grasping gripper measures the object's width, and commanding
        that would let go); else the measured arm: something else moved it, and the hold is where it now is,
        never a drive back."""
        if self._at_last_command(measured):
            self.started_from = "the last command" if self._sent else "the driver's held target"
            return self._within_limits(self._last_command())
        self.started_from = "the measured arm"
        return self._within_limits(measured)

    def _follow(self, now_s: float) -> None:
        times, positions = self.aggregator.targets(now_s)
        if len(times):
            self.trajectory.set_waypoints(times, positions)

    def _stop(self, state: State) -> None:
        if not self.trajectory.holding:
            self.trajectory.hold()  # decelerate within the jerk limits
            self.counters.holds += 1
        self._drop_chunks()
        self.state = state

    def _drop_chunks(self) -> None:
        if self.aggregator is not None:
            self.aggregator.clear()

    def _count(self, violations: list[Violation]) -> None:
        for v in violations:
            self.counters.by_rule[v.rule] = self.counters.by_rule.get(v.rule, 0) + 1

    def _state_at(self, stamp_s: float) -> np.ndarray | None:
        """The measured state nearest to a time (the observation a chunk was computed from)."""
        if not self._history:
            return None
        return min(self._history, key=lambda item: abs(item[0] - stamp_s))[1]
