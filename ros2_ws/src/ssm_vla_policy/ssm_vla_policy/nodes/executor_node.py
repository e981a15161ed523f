"""executor: action chunks in, a safe 200 Hz joint command stream to the Piper driver out.

All logic lives in ssm_vla_policy.execution (ROS-free, tested without a graph); this node wires it:
joint_states_single, arm_status (the firmware's status, when the driver publishes it), joint_ctrl (the
targets the driver holds: where a new executor starts) and action_chunk in; joint_ctrl_single (the real
driver's command topic; remap it to /joint_states for AgileX's stock launch), enable_flag,
planned_trajectory and /diagnostics out; estop, release_estop and go_home services.
"""

from __future__ import annotations

import threading
import time

from builtin_interfaces.msg import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Header
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ssm_vla.config import ConfigError
from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK, JointStateError, joint_positions
from piper_msgs.msg import PiperStatusMsg
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_policy.execution.control_loop import ControlLoop, freeze_startup_objects
from ssm_vla_policy.execution.executor_core import ExecutorCore, State
from ssm_vla_policy.execution.firmware_status import ArmStatus, Severity
from ssm_vla_policy.execution.safety import RELEASED_LATCHED
from ssm_vla_policy.execution.state_input import state_times
from ssm_vla_policy.parameters import ExecutorParameters
from ssm_vla_ros import qos
from ssm_vla_ros.chunk_messages import Chunk, chunk_from_message
from ssm_vla_ros.driver_commands import joint_command_fields
from ssm_vla_ros.node_runtime import (
    ERROR,
    OK,
    WARN,
    DiagnosticsPublisher,
    NodeConfigError,
    RCLError,
    declare_parameters,
    diagnostic_status,
    run_node,
)

DESCRIPTION = "Piper trajectory executor: action chunks in, jerk-limited, safety-checked joint commands out."


class ExecutorNode(Node):
    def __init__(self) -> None:
        super().__init__("executor")
        p = declare_parameters(self, ExecutorParameters, "executor parameters")
        try:
            self._core = ExecutorCore(p.executor_config())
        except (ConfigError, ValueError) as exc:
            raise NodeConfigError(str(exc)) from None
        self._trigger, priority, self._chunk_delay_s = p.cycle_trigger, p.realtime_priority, p.lockstep_chunk_delay_s
        config = self._core.config
        self._pending_chunks: list[tuple[ActionChunk, Chunk]] = []
        self._last_state_stamp: tuple[int, int] | None = None  # (sec, nanosec) of the newest joint state
        self._last_command: JointState | None = None
        self._auto_enable = p.auto_enable
        self._command_pub = self.create_publisher(JointState, DRIVER.joint_command, qos.COMMANDS)
        # Latched (transient local): the one enable is sent when the driver listens, and a tool that joins
        # later (a recorder, a test) still learns that it was; the driver's volatile subscription is compatible.
        self._enable_pub = self.create_publisher(Bool, DRIVER.enable, qos.LATCHED)
        self._plan_pub = self.create_publisher(JointTrajectory, STACK.planned_trajectory, qos.STATUS)
        # One per chunk received, stamped with it: a lock-step sim waits for it before the chunk is due.
        self._receipt_pub = self.create_publisher(Header, STACK.chunk_receipts, qos.COMMANDS)
        self.create_subscription(JointState, DRIVER.joint_states, self._on_state, qos.DRIVER_FEEDBACK)
        self.create_subscription(ActionChunk, STACK.action_chunk, self._on_chunk, qos.COMMANDS)
        self.create_subscription(PiperStatusMsg, DRIVER.arm_status, self._on_arm_status, qos.DRIVER_FEEDBACK)
        self.create_subscription(JointState, DRIVER.joint_ctrl, self._on_driver_target, qos.DRIVER_FEEDBACK)
        self._arm_status: ArmStatus | None = None
        self._arm_status_at: float | None = None  # monotonic time of the newest arm_status
        self.create_service(Trigger, STACK.estop_service, self._on_estop)
        self.create_service(Trigger, STACK.release_estop_service, self._on_release)
        self.create_service(Trigger, STACK.go_home_service, self._on_home)
        # The control thread and the executor's callbacks both reach into the core.
        self._core_lock = threading.Lock()
        self._loop = None
        if self._trigger == "timer":
            try:
                self._loop = ControlLoop(config.command_period_s, self._timed_cycle, priority)
            except ValueError as exc:
                raise NodeConfigError(f"realtime_priority: {exc}") from None
        else:  # no state, no cycle: nothing is computed from a stale state; the watchdog still reports
            self.create_timer(0.05, self._check_state_age)
        self._diagnostics = DiagnosticsPublisher(self, self._collect_diagnostics)
        # Not at once: the driver's side of the match may lag ours, and a message it sees before then is lost.
        self._enable_timer = self.create_timer(0.5, self._maybe_enable) if self._auto_enable else None
        self._last = None
        self._logged_state = None
        if self._loop is not None:
            freeze_startup_objects()
            self._loop.start()
        config = self._core.config
        self.get_logger().info(
            f"executor up: {config.aggregation} aggregation, tool orientation {config.tool_orientation}, "
            f"cycles on {self._trigger}, "
            f"{'DRY RUN (no commands sent)' if config.safety.dry_run else 'commands on ' + DRIVER.joint_command}; "
            "waiting for joint states")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _maybe_enable(self) -> None:
        """Send one enable once the driver is heard and listening, and never again on its own: the real driver
        answers every enable with EnableArm and a gripper close (the gripper would dip each time). The timer runs
        on the node's clock, so in a lock-step sim the enable lands on the same tick in every run."""
        with self._core_lock:
            heard = self._core.measured() is not None
        if heard and self._enable_pub.get_subscription_count() > 0:
            self._enable_pub.publish(Bool(data=True))
            self.get_logger().info(f"auto_enable: enabling the arm on {DRIVER.enable} (once)")
            self._enable_timer.cancel()

    def _on_state(self, msg: JointState) -> None:
        try:
            positions = joint_positions(msg, DRIVER_JOINT_NAMES)
            # Cycles triggered by states run on the driver's clock: its stamp is the time they describe.
            last = self._last_state_stamp
            now, measured_at = state_times(msg.header.stamp.sec, msg.header.stamp.nanosec, self._now(),
                                           self._trigger == "joint_state",
                                           None if last is None else last[0] + last[1] * 1e-9)
        except JointStateError as exc:
            self.get_logger().error(f"{exc}: ignored", throttle_duration_sec=5.0)
            return
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self._trigger == "joint_state" and stamp == self._last_state_stamp and msg.header.stamp.sec:
            # The same tick again (a lock-step sim re-sends it while it waits): a second cycle would step the
            # trajectory with no time passed. Answer it with the same command, in case that one was lost.
            last = self._last_command
            if last is not None and (last.header.stamp.sec, last.header.stamp.nanosec) == stamp:
                self._command_pub.publish(last)
            if self._last is None or self._last.state != State.WAITING_FOR_STATE:
                return
            # This tick's first send found the executor waiting for the driver's held target; the target may have
            # come since (the sim re-sends it with the tick), and nothing was stepped: cycle on this tick again.
        self._last_state_stamp = stamp
        with self._core_lock:
            ignored = self._core.on_joint_state(now, positions, measured_at)
        if ignored:
            self.get_logger().error(ignored, throttle_duration_sec=5.0)
        if self._pending_chunks:
            due, waiting = [], []
            for pending in self._pending_chunks:
                (due if pending[1].stamp_s + self._chunk_delay_s <= now + 1e-9 else waiting).append(pending)
            self._pending_chunks = waiting
            for msg_chunk, chunk in due:
                self._apply_chunk(msg_chunk, chunk, now)
        if self._trigger == "joint_state":
            self._cycle(now, msg.header.stamp)

    def _on_driver_target(self, msg: JointState) -> None:
        if self._last_command is not None:  # only a start uses it: from the first command on, its own are used
            return
        try:
            positions = joint_positions(msg, DRIVER_JOINT_NAMES)
        except JointStateError as exc:
            self.get_logger().error(f"{DRIVER.joint_ctrl}: {exc}: ignored", throttle_duration_sec=5.0)
            return
        with self._core_lock:
            ignored = self._core.on_driver_target(positions)
        if ignored:
            self.get_logger().error(f"{DRIVER.joint_ctrl}: {ignored}", throttle_duration_sec=5.0)

    def _on_arm_status(self, msg: PiperStatusMsg) -> None:
        status = ArmStatus(
            ctrl_mode=msg.ctrl_mode, arm_status=msg.arm_status, mode_feedback=msg.mode_feedback,
            teach_status=msg.teach_status, motion_status=msg.motion_status, trajectory_num=msg.trajectory_num,
            err_code=msg.err_code,
            angle_limit=tuple(bool(getattr(msg, f"joint_{i}_angle_limit")) for i in range(1, 7)),
            communication_error=tuple(bool(getattr(msg, f"communication_status_joint_{i}")) for i in range(1, 7)))
        with self._core_lock:
            before = self._core.firmware
            verdict = self._core.on_arm_status(status)
        self._arm_status, self._arm_status_at = status, time.monotonic()
        if (verdict.severity, verdict.reason) != (before.severity, before.reason):  # transitions, not every message
            if verdict.severity is Severity.ESTOP:
                self.get_logger().error(f"firmware error, e-stop latched: {verdict.reason}")
            elif verdict.severity is Severity.HOLD:
                self.get_logger().warn(f"firmware: {verdict.reason}: holding")
            else:
                self.get_logger().info(f"firmware status: {verdict.reason or 'normal'}")

    def _timed_cycle(self) -> None:
        if not self.context.ok():  # shutting down (SIGINT/SIGTERM): the node is going, and so is the loop
            self._loop.stop()
            return
        stamp = self.get_clock().now()
        try:
            self._cycle(stamp.nanoseconds * 1e-9, stamp.to_msg())
        except RCLError:
            if self.context.ok():
                raise
            self._loop.stop()  # the context went down between the check and the publish

    def _check_state_age(self) -> None:
        with self._core_lock:
            expired = self._core.measured() is not None and self._core.safety.state_watchdog.expired(self._now())
            if expired:
                self._last = self._core.cycle(self._now())  # reports NO_STATE and sends nothing
        if expired:
            self._log_transition(self._last)

    def _on_chunk(self, msg: ActionChunk) -> None:
        chunk = chunk_from_message(msg)
        if self._chunk_delay_s >= 0:  # lock-step: the state callback applies it at its tick
            self._pending_chunks.append((msg, chunk))
        else:
            self._apply_chunk(msg, chunk, self._now())
        self._receipt_pub.publish(Header(stamp=msg.header.stamp))

    def _apply_chunk(self, msg: ActionChunk, chunk: Chunk, now: float) -> None:
        with self._core_lock:
            reason = self._core.on_chunk(now, chunk)
        if reason:
            # not "holding": the plan already under way goes on; the chunk watchdog holds if no good chunk follows
            self.get_logger().error(f"rejected action chunk (the current plan goes on): {reason}")
            return
        self._publish_plan(msg.header.stamp)

    def _publish_plan(self, stamp) -> None:
        planned = self._core.planned
        plan = JointTrajectory(joint_names=list(DRIVER_JOINT_NAMES))
        plan.header.stamp = stamp
        for i, target in enumerate(planned.targets):
            t = (i + 1) * planned.period_s
            plan.points.append(JointTrajectoryPoint(
                positions=[float(v) for v in target],
                time_from_start=Duration(sec=int(t), nanosec=round((t % 1) * 1e9))))
        self._plan_pub.publish(plan)

    def _cycle(self, now: float, stamp) -> None:
        with self._core_lock:
            result = self._core.cycle(now)
        self._last = result
        self._log_transition(result)
        if result.command is None:
            return
        if self._last_command is None:
            self.get_logger().info(f"first command: starting from {self._core.started_from}")
        names, position, velocity = joint_command_fields(result.command)
        command = JointState(name=names, position=position, velocity=velocity)
        command.header.stamp = stamp  # lock-step sims wait for a command stamped with their tick
        self._command_pub.publish(command)
        self._last_command = command

    def _log_transition(self, result) -> None:
        if result.state == self._logged_state:  # log transitions, not every cycle
            return
        if result.reason:
            self.get_logger().warn(f"{result.state.value}: {result.reason}")
        else:
            self.get_logger().info(result.state.value)
        self._logged_state = result.state

    def _on_estop(self, request, response):
        with self._core_lock:
            self._core.estop("e-stop service called")
        response.success, response.message = True, "e-stop latched: holding; call release_estop to clear"
        return response

    def _on_release(self, request, response):
        with self._core_lock:
            reason = self._core.safety.estop.reason
            self._core.release_estop()
        response.success = True
        response.message = f"{RELEASED_LATCHED}{reason}" if reason else "no e-stop was latched"
        if reason:
            self.get_logger().warn(f"e-stop released by a service call; it was latched by: {reason}")
        return response

    def _on_home(self, request, response):
        with self._core_lock:  # the checks and the move see one state: the control thread cannot cut between
            if self._core.safety.estop.active:
                response.success, response.message = False, "e-stop active: release it first"
            elif self._core.firmware.severity is Severity.HOLD:
                response.success, response.message = False, f"firmware: {self._core.firmware.reason}"
            elif self._core.measured() is None:
                response.success, response.message = False, "no joint state yet"
            else:
                self._core.go_home(self._now())
                response.success, response.message = True, "going home"
        return response

    def _collect_diagnostics(self):
        with self._core_lock:  # one consistent snapshot of the counters and states the control thread changes
            return self._diagnostics_locked()

    def _diagnostics_locked(self):
        core, now = self._core, self._now()
        counters = core.counters
        state = self._last.state if self._last else State.WAITING_FOR_STATE
        level = ERROR if state in (State.ESTOP, State.NO_STATE) else WARN if state == State.HOLDING else OK
        chunk_age = core.safety.chunk_watchdog.age(now)
        return [
            diagnostic_status(level, "executor: motion", state.value + (f" ({self._last.reason})" if self._last and
                                                                        self._last.reason else ""), {
                "dry_run": core.config.safety.dry_run, "aggregation": core.config.aggregation,
                "tool_orientation": core.config.tool_orientation,
                "chunk_age_s": f"{chunk_age:.3f}" if chunk_age is not None else "none"}),
            diagnostic_status(WARN if counters.chunks_rejected else OK, "executor: chunks",
                              counters.last_rejection or "no chunk rejected", {
                                  "accepted": counters.chunks_accepted, "rejected": counters.chunks_rejected,
                                  "rows_at_nearest_pose": counters.rows_at_nearest_pose}),
            *self._loop_status(),
            self._firmware_status(),
            diagnostic_status(WARN if counters.by_rule else OK, "executor: safety",
                              "limits hit" if counters.by_rule else "no limit hit",
                              {"holds": counters.holds, "watchdog_trips": counters.watchdog_trips,
                               "late_chunk_holds": counters.late_chunk_holds,
                               **{f"rule_{k}": v for k, v in counters.by_rule.items()}}),
        ]

    def _firmware_status(self):
        status, verdict = self._arm_status, self._core.firmware
        if status is None:
            return diagnostic_status(OK, "executor: firmware", f"no {DRIVER.arm_status} heard (the sim or driver may "
                                     "not publish it)", {})
        level = {Severity.OK: WARN if verdict.reason else OK, Severity.HOLD: WARN, Severity.ESTOP: ERROR}
        return diagnostic_status(level[verdict.severity], "executor: firmware", verdict.reason or "normal", {
            "ctrl_mode": status.ctrl_mode, "arm_status": status.arm_status, "err_code": status.err_code,
            "motion_status": status.motion_status, "age_s": f"{time.monotonic() - self._arm_status_at:.2f}"})

    def _loop_status(self):
        loop = self._loop
        if loop is None:
            return []
        values = {"cycles": loop.cycles, "overruns": loop.overruns, "realtime_priority": loop.priority}
        return [diagnostic_status(WARN if loop.priority_error or not loop.running else OK, "executor: control loop",
                                  loop.priority_error or ("running" if loop.running else "stopped"), values)]

    def destroy_node(self) -> None:
        if self._loop is not None:
            self._loop.stop()
        super().destroy_node()


def main(argv=None) -> int:
    return run_node(ExecutorNode, DESCRIPTION, argv)
