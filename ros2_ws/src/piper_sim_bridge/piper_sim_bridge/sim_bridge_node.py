"""sim_bridge: the PyBullet Piper behind the real driver's topics, with cameras and episodes.

Driver side (as piper_ctrl_single_node): publishes joint_states_single and joint_states_feedback
(joint1..joint6 + gripper opening in metres), joint_ctrl (the targets it holds), arm_status
(piper_msgs/PiperStatusMsg; faults can be injected with the fault_* parameters) at 200 Hz, and
end_pose / end_pose_stamped (link6 flange in base_link, from the description's kinematics); takes
joint_ctrl_single (see driver_interface.py for the rules) and enable_flag, ignoring commands until
enabled and holding the last target when commands stop. Commands stamped before the latest episode reset
are ignored too: they were sent for the arm as it was before the reset teleported it.

Sim side: RGB (rgb8) + metric depth (32FC1) + CameraInfo per camera, stamped with the camera's
optical frame id (scene_camera_optical_frame, wrist_camera_optical_frame: frames of the robot
description; no TF is published); /clock; episode_status; the reset_episode service.

Timing: `realtime` steps at wall-clock speed; `lockstep` steps as fast as the awaited streams
answer (lockstep_wait_for), so an episode's outcome does not depend on the machine's speed. When a
policy node answers the frames, `episode` in lockstep_wait_for also waits at the start of every
episode and subtask until the policy has acknowledged it (PolicyStatus.episode_id, subtask), so the
next frame never reaches a policy still in the old one.
Other nodes use use_sim_time:=true.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from geometry_msgs.msg import Pose, PoseStamped
from piper_msgs.msg import PiperStatusMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Header

from piper_sim_bridge.driver_interface import (
    FirmwareFault,
    JointStateFault,
    arm_status_fields,
    faulted_joint_state,
    joint_state_fields,
)
from piper_sim_bridge.episodes import SETTLE_S, EpisodeRun
from piper_sim_bridge.expert_responder import ExpertResponder
from piper_sim_bridge.lockstep import STREAMS, StampBarrier
from piper_sim_bridge.parameters import SimBridgeParameters
from piper_sim_bridge.ros_conversions import episode_status, image_messages, pose_message
from piper_sim_bridge.world import DEFAULT_CAMERAS, CameraConfig, PiperWorld, RenderError
from ssm_vla.interface import DRIVER, DRIVER_PERIOD_S, STACK, camera_topic
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite
from ssm_vla_msgs.msg import ActionChunk, EpisodeStatus, PolicyStatus, SimStatus
from ssm_vla_msgs.srv import ResetEpisode
from ssm_vla_ros import qos
from ssm_vla_ros.driver_commands import CommandRejected, JointTarget, command_layout_problem, parse_joint_command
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
    to_seconds,
    to_time,
)

DESCRIPTION = "PyBullet stand-in for the Piper driver (piper_ctrl_single_node), with RGB-D cameras and episodes."
CONTROL_HZ = 1.0 / DRIVER_PERIOD_S  # the real driver's loop rate (200 Hz)
EPISODE_STATUS_EVERY_TICKS = 20
LOCKSTEP_RESEND_S = 0.25  # while lock-step waits, this tick's messages are sent again this often
RESET_TIMEOUT_S = 30.0


@dataclass
class _ResetRequest:
    tasks: list[str]
    seed: int
    variant: str
    instructions: list[str] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)
    result: tuple[bool, str] | None = None
    status: EpisodeStatus | None = None


def _csv(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def _segment_key(episode_id: int, subtask: int) -> float:
    """(episode, subtask) as one number that grows with both (a chain has far fewer than 1000 subtasks)."""
    return float(episode_id) * 1000.0 + float(subtask)


FAULT_PARAMETERS = ("fault_arm_status", "fault_err_code", "fault_ctrl_mode", "fault_angle_limit_joints",
                    "fault_communication_joints")
STATE_FAULT_PARAMETERS = ("fault_joint_states", "fault_joint_states_joint")


def state_fault_from_parameters(values: dict) -> JointStateFault:
    """The joint-state fault the fault_joint_states parameters describe; ValueError names a bad one."""
    return JointStateFault(kind=values["fault_joint_states"], joint=values["fault_joint_states_joint"])


def fault_from_parameters(values: dict) -> FirmwareFault:
    """The injected fault the fault_* parameters describe; ValueError names a bad one."""
    def joints(name: str) -> tuple[int, ...]:
        try:
            found = tuple(int(item) for item in _csv(values[name]))
        except ValueError:
            raise ValueError(f"{name}: a comma-separated list of joint numbers 1..6, got {values[name]!r}") from None
        if any(not 1 <= j <= 6 for j in found):
            raise ValueError(f"{name}: joint numbers are 1..6, got {values[name]!r}")
        return found

    if not 0 <= values["fault_arm_status"] <= 0xFF:
        raise ValueError(f"fault_arm_status must be a uint8 code, got {values['fault_arm_status']}")
    if not -1 <= values["fault_ctrl_mode"] <= 0xFF:
        raise ValueError(f"fault_ctrl_mode must be a uint8 code or -1, got {values['fault_ctrl_mode']}")
    if not 0 <= values["fault_err_code"] < 2**63:
        raise ValueError(f"fault_err_code must be >= 0, got {values['fault_err_code']}")
    return FirmwareFault(arm_status=values["fault_arm_status"], err_code=values["fault_err_code"],
                         ctrl_mode=None if values["fault_ctrl_mode"] < 0 else values["fault_ctrl_mode"],
                         angle_limit_joints=joints("fault_angle_limit_joints"),
                         communication_joints=joints("fault_communication_joints"))


class SimBridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("piper_sim_bridge")
        p = declare_parameters(self, SimBridgeParameters, "piper_sim_bridge parameters")
        self._variant, self._mode, wait_for = p.scene_variant, p.timing_mode, _csv(p.lockstep_wait_for)
        self._wait_warn_s, self._answer_latency_s = p.lockstep_warn_after_s, p.lockstep_policy_latency_s
        camera_names, width, height, camera_hz = list(p.cameras), p.camera_width, p.camera_height, p.camera_rate_hz
        tasks, seed, self._enabled, self._start_pose = _csv(p.episode_tasks), p.episode_seed, p.start_enabled, p.start_pose
        fault_values = {name: getattr(p, name) for name in FAULT_PARAMETERS}
        try:
            self._fault = fault_from_parameters(fault_values)
        except ValueError as exc:
            raise NodeConfigError(str(exc)) from None
        self._fault_values = fault_values
        state_fault_values = {name: getattr(p, name) for name in STATE_FAULT_PARAMETERS}
        try:
            self._state_fault = state_fault_from_parameters(state_fault_values)
        except ValueError as exc:
            raise NodeConfigError(str(exc)) from None
        self._state_fault_values = state_fault_values
        self._commanded = False  # an enabled arm took a command: the firmware is in CAN command mode
        expert = p.expert_policy
        unknown = [s for s in wait_for if s not in STREAMS]
        if unknown:
            raise NodeConfigError(f"lockstep_wait_for: unknown stream(s) {unknown}; known: {', '.join(STREAMS)}")
        if "chunk_receipt" in wait_for and "action_chunk" not in wait_for:
            raise NodeConfigError("lockstep_wait_for: chunk_receipt is part of action_chunk's answer: give both")
        self._wait_for = wait_for if self._mode == "lockstep" else []
        if not 0 < camera_hz <= CONTROL_HZ or abs(CONTROL_HZ / camera_hz - round(CONTROL_HZ / camera_hz)) > 1e-9:
            raise NodeConfigError(f"camera_rate_hz must divide {CONTROL_HZ:g} Hz (e.g. 10, 20, 25, 40), got {camera_hz}")
        self._camera_every = round(CONTROL_HZ / camera_hz)
        if not 0 <= self._answer_latency_s < 1.0 / camera_hz:
            # A longer latency lets the next frame's answer overtake this one's at the barrier.
            raise NodeConfigError(f"lockstep_policy_latency_s must be in [0, {1.0 / camera_hz:g}) s (one camera "
                                  f"period), got {self._answer_latency_s}")
        self._unanswered: deque[float] = deque()  # frame times whose action chunk lock-step still awaits
        defaults = {c.name: c for c in DEFAULT_CAMERAS}
        unknown = [n for n in camera_names if n not in defaults]
        if unknown:
            raise NodeConfigError(f"cameras: unknown camera(s) {unknown}; known: {', '.join(defaults)}")
        cameras = [CameraConfig(n, width, height, defaults[n].vertical_fov_deg, defaults[n].near, defaults[n].far)
                   for n in camera_names]
        self._suite = load_suite()
        # Before any enable_flag message the sim holds its start pose: the real arm rests in its rest pose then
        # (start_pose:=rest), and a home pose with the motors off is no state a real arm is found in.
        self._world = PiperWorld(cameras=cameras)
        self._lock = threading.RLock()
        self._barrier = StampBarrier()
        self._episode_ack_due: float | None = None  # the (episode, subtask) key lock-step waits for, if any
        self._episode_id = 0
        self._run: EpisodeRun | None = None
        self._accepted = self._rejected = self._ignored = 0
        self._predating = 0  # commands stamped before the current episode's reset, ignored
        self._episode_start_s = 0.0  # sim time the current episode started (its reset done)
        self._last_rejection = ""
        self._odd_layouts, self._last_odd_layout = 0, ""  # accepted commands not laid out joint1..joint6, gripper
        self._render_error = ""
        self._waiting_since: float | None = None
        self._rtf = 0.0
        self._sent: list = []  # (publisher, message) of the current tick, for lock-step re-sends
        self._tick_state: JointState | None = None  # the current tick's joint state, before any injected fault
        self._frame_sent: list = []  # the camera messages of the newest tick with frames
        self._frame_is_current = False  # ... which is the current tick

        self._clock_pub = self.create_publisher(Clock, "/clock", qos.STATUS)
        self._state_pub = self.create_publisher(JointState, DRIVER.joint_states, qos.DRIVER_FEEDBACK)
        self._pose_pub = self.create_publisher(Pose, DRIVER.end_pose, qos.DRIVER_FEEDBACK)
        self._pose_stamped_pub = self.create_publisher(PoseStamped, DRIVER.end_pose + "_stamped", qos.DRIVER_FEEDBACK)
        self._camera_pubs = {
            c.name: (self.create_publisher(Image, camera_topic(c.name, "rgb"), qos.SENSOR_DATA),
                     self.create_publisher(Image, camera_topic(c.name, "depth"), qos.SENSOR_DATA),
                     self.create_publisher(CameraInfo, camera_topic(c.name, "rgb_info"), qos.SENSOR_DATA),
                     self.create_publisher(CameraInfo, camera_topic(c.name, "depth_info"), qos.SENSOR_DATA))
            for c in cameras
        }
        self._episode_pub = self.create_publisher(EpisodeStatus, STACK.episode_status, qos.STATUS)
        self._feedback_pub = self.create_publisher(JointState, DRIVER.joint_states_feedback, qos.DRIVER_FEEDBACK)
        self._joint_ctrl_pub = self.create_publisher(JointState, DRIVER.joint_ctrl, qos.DRIVER_FEEDBACK)
        self._arm_status_pub = self.create_publisher(PiperStatusMsg, DRIVER.arm_status, qos.DRIVER_FEEDBACK)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_subscription(JointState, DRIVER.joint_command, self._on_command, qos.COMMANDS)
        self.create_subscription(Bool, DRIVER.enable, self._on_enable, qos.COMMANDS)
        self.create_subscription(ActionChunk, STACK.action_chunk, self._on_chunk_seen, qos.COMMANDS)
        self.create_subscription(Header, STACK.chunk_receipts,
                                 lambda m: self._barrier.note("chunk_receipt", to_seconds(m.stamp)), qos.COMMANDS)
        # A policy that replans every few frames passes over the others, and says so in its status.
        self.create_subscription(PolicyStatus, STACK.policy_status, self._on_policy_status, qos.STATUS)
        self.create_service(ResetEpisode, STACK.reset_episode_service, self._on_reset)
        # Both status streams on one 1 Hz timer, and both at once when the expert's state changes (_report).
        self._diagnostics = DiagnosticsPublisher(self, self._collect_diagnostics, period_s=None)
        self._sim_status_pub = self.create_publisher(SimStatus, STACK.sim_status, qos.STATUS)
        self.create_timer(1.0, self._report)
        self._expert = ExpertResponder(self, self._lock, CONTROL_HZ, self._report, p.expert_action_space,
                                       p.expert_horizon, p.expert_period_s) if expert else None

        self._requests: queue.Queue[_ResetRequest] = queue.Queue()
        first = _ResetRequest(tasks, seed, self._variant)
        self._requests.put(first)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="sim-loop", daemon=True)
        self._thread.start()
        try:
            self._wait_for_first_episode(first)
        except BaseException:
            # Also a SIGINT that lands before the first episode is up: nobody holds this half-made
            # node to destroy it, and a sim loop left running would die with the interpreter mid-tick.
            self._stop_loop()
            raise
        self.get_logger().info(f"{self._mode} mode, variant {self._variant}; {first.result[1]}")

    def _wait_for_first_episode(self, first: _ResetRequest) -> None:
        """Until the sim loop has started the first episode, or NodeConfigError saying why it did not.

        The node is on the graph while it waits, so a SIGINT may land here. Under rclpy that raises nothing in this
        thread: it shuts the context down, and the loop's reset may then end on a publish refused (its request
        released unserved). Waiting out RESET_TIMEOUT_S would keep the process alive for 30 s, so the wait ends
        with the context, as the spin would have."""
        deadline = time.monotonic() + RESET_TIMEOUT_S
        while self.context.ok() and not first.done.wait(0.1):
            if time.monotonic() > deadline:
                raise NodeConfigError("first episode: timed out")
        if not self.context.ok():  # also a reset released unserved because the loop ended with the context
            raise ExternalShutdownException()
        if first.result is None or not first.result[0]:
            raise NodeConfigError(f"first episode: {first.result[1] if first.result else 'the sim loop ended'}")

    # -- inputs ----------------------------------------------------------------------------------
    def _on_enable(self, msg: Bool) -> None:
        with self._lock:
            changed = bool(msg.data) != self._enabled
            if msg.data:
                # As the driver: EnableArm holds the arm where it is, then the gripper is cleared and sent to
                # 0 mm (closed) on every enable, even of an enabled arm.
                state = self._world.robot_state()
                arm = state.arm_positions if not self._enabled else self._world.target.arm
                self._world.command(JointTarget(arm, 0.0, self._world.target.speed_fraction,
                                                self._world.target.gripper_force))
            self._enabled = bool(msg.data)
            self._commanded = self._commanded and self._enabled
            self._world.limp = not self._enabled  # DisableArm turns the motor drivers off: the arm is limp
        if changed:
            self.get_logger().info(f"arm {'enabled' if msg.data else 'disabled (motors off: limp)'}")

    def _on_command(self, msg: JointState) -> None:
        try:
            with self._lock:
                if not self._enabled:
                    self._ignored += 1
                    if self._ignored == 1 or self._ignored % 200 == 0:
                        self.get_logger().warn(f"ignoring joint commands until enabled ({self._ignored} so far)")
                    return
                stamp_s = to_seconds(msg.header.stamp)
                if stamp_s and stamp_s < self._episode_start_s:
                    # Sent before the reset teleported the arm (in flight meanwhile): applied, it would drive the
                    # arm back toward where the last episode had it. A real arm never jumps like this; the sim's does.
                    self._predating += 1
                    if self._predating == 1 or self._predating % 200 == 0:
                        self.get_logger().warn(
                            f"ignoring a joint command stamped {stamp_s:.3f} s, before the episode's reset at "
                            f"{self._episode_start_s:.3f} s ({self._predating} so far)")
                    return
                target = parse_joint_command(msg.name, msg.position, msg.velocity, msg.effort,
                                             self._world.description, self._world.target)
                self._world.command(target)
                self._commanded = True
                self._accepted += 1
                layout = command_layout_problem(msg.name)
                if layout is not None:
                    self._odd_layouts += 1
                    self._last_odd_layout = layout
        except CommandRejected as exc:
            self._rejected += 1
            self._last_rejection = str(exc)
            self.get_logger().error(f"rejected joint command, holding the last target: {exc}")
        finally:
            self._barrier.note("joint_command", to_seconds(msg.header.stamp))

    def _on_chunk_seen(self, msg: ActionChunk) -> None:
        self._barrier.note("policy_chunk", to_seconds(msg.header.stamp))
        self._barrier.note("action_chunk", to_seconds(msg.header.stamp))

    def _on_policy_status(self, msg: PolicyStatus) -> None:
        self._barrier.note("policy_chunk", to_seconds(msg.chunk_stamp))  # first: the answer may be this chunk
        self._barrier.note("action_chunk", to_seconds(msg.observation_stamp))
        self._barrier.note("episode", _segment_key(msg.episode_id, msg.subtask))

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        state_faults = {p.name: p.value for p in parameters if p.name in STATE_FAULT_PARAMETERS}
        faults = {p.name: p.value for p in parameters if p.name in FAULT_PARAMETERS}
        if not state_faults and not faults:
            return SetParametersResult(successful=True)
        # every parameter the callback is given is checked before any applies (set_parameters gives them one by one)
        state_values, values = {**self._state_fault_values, **state_faults}, {**self._fault_values, **faults}
        try:
            state_fault, fault = state_fault_from_parameters(state_values), fault_from_parameters(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._state_fault, self._state_fault_values = state_fault, state_values
            self._fault, self._fault_values = fault, values
        if state_faults:
            self.get_logger().warn(f"{DRIVER.joint_states} fault injected: {state_fault}" if state_fault.kind else
                                   f"{DRIVER.joint_states} fault cleared")
        if faults:
            self.get_logger().warn(f"arm_status fault injected: {fault}" if fault != FirmwareFault() else
                                   "arm_status faults cleared")
        return SetParametersResult(successful=True)

    def _on_reset(self, request: ResetEpisode.Request, response: ResetEpisode.Response):
        # The sim loop's thread does the reset: one thread owns all stepping, so an episode runs the
        # same whichever thread asked for it.
        pending = _ResetRequest(list(request.tasks), request.seed, request.variant or self._variant,
                                list(request.instructions))
        self._requests.put(pending)
        if not pending.done.wait(RESET_TIMEOUT_S):
            response.success, response.message = False, f"the sim loop did not reset within {RESET_TIMEOUT_S} s"
            return response
        if pending.result is None:  # released unserved: the loop ended (shutting down, or an error it logged)
            response.success, response.message = False, "the sim loop ended before it could reset"
            return response
        response.success, response.message = pending.result
        if pending.status is not None:
            response.status = pending.status  # as the episode started (the loop has moved on since)
        return response

    def _serve_requests(self) -> bool:
        """Carry out queued resets (in the loop's thread); True if any was done."""
        served = False
        while not self._requests.empty():
            pending = self._requests.get_nowait()
            try:
                pending.result = self._reset(pending.tasks, pending.seed, pending.variant, pending.instructions)
                if self._run is not None:
                    pending.status = episode_status(self._run, self._episode_id, self._world.sim_time)
            finally:  # also when the reset ends in an error: its asker must not wait out RESET_TIMEOUT_S
                pending.done.set()
            served = True
        return served

    def _release_requests(self) -> None:
        """Resets still queued when the loop ends are released unserved (result None): nobody will serve them."""
        while not self._requests.empty():
            self._requests.get_nowait().done.set()

    def _reset(self, tasks: list[str], seed: int, variant: str, instructions=()) -> tuple[bool, str]:
        try:
            spec = plan_episode(self._suite, tasks, seed, variant, instructions=instructions)
        except (KeyError, ValueError) as exc:
            message = str(exc.args[0]) if exc.args else str(exc)
            self.get_logger().error(f"reset refused: {message}")
            return False, message
        with self._lock:
            # Start every episode on the camera grid of the sim clock (the clock only jumps forward, as it does
            # over the settling): frames then keep one period from the last episode's, whenever the reset came,
            # so rate caps downstream treat every run of an episode alike.
            settle = round(SETTLE_S * self._world.physics.control_hz)
            self._world.skip_ticks((-(self._world.tick + settle)) % self._camera_every)
            self._run = EpisodeRun(self._world, self._suite, spec, start_pose=self._start_pose)
            self._run.start()
            self._episode_start_s = self._world.sim_time
            self._unanswered.clear()  # frames of the last episode: the policy drops them
            self._episode_id += 1
            self._variant = variant
            if self._expert is not None:
                self._expert.new_episode(self._run, self._episode_id)
            self._episode_pub.publish(episode_status(self._run, self._episode_id, self._world.sim_time))
            self._expect_segment_ack()
        return True, f"episode {self._episode_id}: {', '.join(spec.tasks)} (seed {seed}, variant {variant})"

    # -- the sim loop ----------------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            self._run_loop()
        except RCLError:
            if self.context.ok():
                raise
            # SIGINT/SIGTERM shut the context down under a publish (even one still in __init__'s
            # first reset): the loop simply ends with the node.
        finally:
            self._release_requests()

    def _run_loop(self) -> None:
        period = 1.0 / CONTROL_HZ
        next_wall = time.monotonic()
        rtf_wall, rtf_sim = time.monotonic(), self._world.sim_time
        while not self._stop.is_set():
            self._serve_requests()
            if self._run is None:  # the first episode failed to start
                return
            self._await_segment_ack()
            with self._lock:
                now_s = self._world.sim_time
                # Frames are phase-locked to the episode start: rendering updates PyBullet's cached
                # link transforms, so its phase must be the same in every run of an episode.
                frame = (self._world.tick - self._run.start_tick) % self._camera_every == 0
                try:
                    self._publish_state(now_s, frame)
                except RCLError:
                    if not self.context.ok():  # shutting down (SIGINT/SIGTERM): the loop ends with it
                        return
                    raise
            if frame and "action_chunk" in self._wait_for:
                self._unanswered.append(now_s)
            for stream in self._wait_for:
                if self._world.sim_time != now_s:  # a reset during the last wait: this tick is gone
                    break
                if stream in ("episode", "chunk_receipt"):  # at the loop's top; part of action_chunk's answer
                    continue
                if stream == "joint_command":
                    self._await(stream, now_s)
                    continue
                while self._unanswered and self._unanswered[0] + self._answer_latency_s <= now_s + 1e-9:
                    self._await(stream, self._unanswered.popleft())
                    if self._world.sim_time != now_s:
                        break
            with self._lock:
                if self._world.sim_time == now_s:  # a reset may have moved time on meanwhile
                    self._world.step()
                    subtask = self._run.current
                    if self._run.update() or self._world.tick % EPISODE_STATUS_EVERY_TICKS == 0:
                        self._episode_pub.publish(episode_status(self._run, self._episode_id, self._world.sim_time))
                    if self._run.current != subtask:
                        self._expect_segment_ack()
            if self._mode == "realtime":
                next_wall += period
                delay = next_wall - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                elif delay < -0.1:  # far behind (a slow render): resume from now rather than rush
                    next_wall = time.monotonic()
            wall = time.monotonic()
            if wall - rtf_wall >= 1.0:
                self._rtf = (self._world.sim_time - rtf_sim) / (wall - rtf_wall)
                rtf_wall, rtf_sim = wall, self._world.sim_time

    def _expect_segment_ack(self) -> None:
        """After publishing the status that starts an episode or subtask: lock-step waits for the policy to take
        it in before the next tick."""
        if "episode" in self._wait_for:
            self._episode_ack_due = _segment_key(self._episode_id, self._run.current)

    def _await_segment_ack(self) -> None:
        started = warned = time.monotonic()
        while self._episode_ack_due is not None and not self._stop.is_set():
            key = self._episode_ack_due
            if self._barrier.wait("episode", key, LOCKSTEP_RESEND_S, cancelled=self._stop.is_set):
                if self._episode_ack_due == key:
                    self._episode_ack_due = None
                continue
            if self._serve_requests():  # a reset: its own key is due now
                continue
            with self._lock:  # a policy that joined late (or missed it) hears the status again
                self._episode_pub.publish(episode_status(self._run, self._episode_id, self._world.sim_time))
            if time.monotonic() - warned >= self._wait_warn_s:
                warned = time.monotonic()
                self.get_logger().warn(f"lock-step: waiting {warned - started:.0f} s for the policy to take in episode "
                                       f"{self._episode_id}, subtask {self._run.current + 1}")

    def _await(self, stream: str, time_s: float) -> None:
        """Block until `stream` answers time_s, re-sending this tick's messages every so often:
        a node that joined late (or missed the first send) then still gets the state to answer."""
        started = warned = time.monotonic()
        self._waiting_since = started
        def answered() -> bool:
            if stream == "action_chunk":
                return self._barrier.wait_answered(time_s, "chunk_receipt" in self._wait_for, LOCKSTEP_RESEND_S,
                                                   cancelled=self._stop.is_set)
            return self._barrier.wait(stream, time_s, LOCKSTEP_RESEND_S, cancelled=self._stop.is_set)

        while not answered():
            if self._stop.is_set() or self._serve_requests():  # a reset moves time on: stop waiting
                break
            with self._lock:
                # With a policy latency the awaited frame is an earlier tick's: send its images again too.
                extra = self._frame_sent if stream == "action_chunk" and not self._frame_is_current else []
                for publisher, message in [*extra, *self._tick_messages()]:
                    publisher.publish(message)
            if time.monotonic() - warned >= self._wait_warn_s:
                warned = time.monotonic()
                self.get_logger().warn(f"lock-step: waiting {warned - started:.0f} s for {stream} stamped {time_s:.3f}")
        self._waiting_since = None

    def _publish_state(self, now_s: float, frame: bool) -> None:
        t = to_time(now_s)
        robot = self._world.robot_state()
        names, position, velocity, effort = joint_state_fields(robot, self._world.description.gripper_max_opening)
        state = JointState(name=names, position=position, velocity=velocity, effort=effort)
        state.header.stamp = t
        flange = pose_message(self._world.link_pose("link6"))
        stamped = PoseStamped(pose=flange)
        stamped.header.stamp, stamped.header.frame_id = t, "base_link"
        target = self._world.target
        # The held target (joint_ctrl) is re-sent with the tick: a new executor waits for it before its first command.
        ctrl = JointState(name=names, position=[*map(float, target.arm), float(target.gripper)])
        ctrl.header.stamp = t
        sent = [(self._clock_pub, Clock(clock=t)), (self._pose_pub, flange), (self._pose_stamped_pub, stamped),
                (self._joint_ctrl_pub, ctrl)]
        images = []
        if frame:
            for name, (rgb_pub, depth_pub, rgb_info_pub, depth_info_pub) in self._camera_pubs.items():
                try:
                    image = self._world.render(name)
                except RenderError as exc:
                    self._render_error = str(exc)
                    self.get_logger().error(f"{exc}; publishing no frame")
                    continue
                rgb, depth, info = image_messages(image, now_s)
                images += [(rgb_pub, rgb), (depth_pub, depth), (rgb_info_pub, info), (depth_info_pub, info)]
        self._sent, self._tick_state = sent + images, state
        for publisher, message in self._tick_messages():
            publisher.publish(message)
        self._publish_driver_extras(t, state, robot)
        if frame:  # the images alone: a re-sent clock or joint state would move time back for every node
            self._frame_sent, self._frame_is_current = images, True
        else:
            self._frame_is_current = False

    def _tick_messages(self) -> list:
        """The current tick's (publisher, message) pairs, its joint state under the fault injected now: a lock-step
        re-send after the fault is cleared then carries the state the graph waits for."""
        state = self._tick_state
        if state is not None and self._state_fault.kind:
            faulted = faulted_joint_state(self._state_fault, list(state.name), list(state.position),
                                          list(state.velocity), list(state.effort))
            state = None if faulted is None else JointState(  # None: a dropped-states fault publishes none
                header=state.header, name=faulted[0], position=faulted[1], velocity=faulted[2], effort=faulted[3])
        clock, *rest = self._sent
        return [clock, *([(self._state_pub, state)] if state is not None else []), *rest]

    def _publish_driver_extras(self, t, state: JointState, robot) -> None:
        """What the driver's loop also publishes; nothing waits for these, so lock-step never re-sends them."""
        feedback = JointState(name=state.name, position=state.position, velocity=state.velocity, effort=state.effort)
        feedback.header.stamp = t
        target = self._world.target
        status = PiperStatusMsg(**arm_status_fields(robot, target, self._world.description, self._enabled,
                                                    self._commanded, self._fault))
        self._feedback_pub.publish(feedback)
        self._arm_status_pub.publish(status)

    # -- health ----------------------------------------------------------------------------------
    def _report(self) -> None:
        """Both status streams at once: every second, and when the expert's state changes."""
        self._publish_sim_status()
        self._diagnostics.publish()

    def _publish_sim_status(self) -> None:
        with self._lock:
            msg = SimStatus(real_time_factor=float(self._rtf), sim_time_s=float(self._world.sim_time),
                            timing_mode=self._mode, expert_state=SimStatus.EXPERT_OFF)
            if self._expert is not None:
                for name, value in self._expert.sim_status_fields().items():
                    setattr(msg, name, value)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._sim_status_pub.publish(msg)

    def _collect_diagnostics(self):
        with self._lock:
            sim = diagnostic_status(OK, "sim_bridge: simulation", f"{self._mode}, variant {self._variant}", {
                "sim_time_s": f"{self._world.sim_time:.3f}", "real_time_factor": f"{self._rtf:.2f}",
                "episode": self._episode_id, "tasks": ",".join(self._run.spec.tasks), "done": self._run.done})
            commands = diagnostic_status(
                WARN if self._rejected else OK, "sim_bridge: commands",
                self._last_rejection or ("enabled" if self._enabled else "disabled: commands ignored"),
                {"enabled": str(self._enabled).lower(), "accepted": self._accepted, "rejected": self._rejected,
                 "ignored_while_disabled": self._ignored, "ignored_from_before_the_reset": self._predating})
        cameras = diagnostic_status(ERROR if self._render_error else OK, "sim_bridge: cameras",
                                    self._render_error or "rendering", {"every_ticks": self._camera_every})
        layout = diagnostic_status(WARN if self._odd_layouts else OK, "sim_bridge: command layout",
                                   self._last_odd_layout or "joint1..joint6, gripper",
                                   {"non_canonical_commands": self._odd_layouts})
        statuses = [sim, commands, layout, cameras]
        if self._expert is not None:
            statuses.append(self._expert.status())
        if self._waiting_since is not None and time.monotonic() - self._waiting_since > 1.0:
            statuses.append(diagnostic_status(WARN, "sim_bridge: lock-step", "waiting for the graph",
                                              {"waiting_s": f"{time.monotonic() - self._waiting_since:.1f}"}))
        return statuses

    def _stop_loop(self) -> None:
        self._stop.set()
        self._barrier.reset()
        if self._thread.is_alive():
            self._thread.join(5.0)
        # A sim thread still stuck under the lock must not keep the node from exiting (SIGINT must end it): the
        # world then goes with the process.
        if self._lock.acquire(timeout=2.0):
            try:
                self._world.close()
            finally:
                self._lock.release()
        else:
            self.get_logger().error("the sim loop did not stop within 7 s: exiting without closing the world")

    def destroy_node(self) -> None:
        self._stop_loop()
        super().destroy_node()


def main(argv=None) -> int:
    return run_node(SimBridgeNode, DESCRIPTION, argv)
