"""policy_node: runs SSM-VLA on synchronised observations and publishes action chunks.

Observations come in on the ROS callback thread, are checked and turned into the policy's frames
(inference/observations.py) and kept as the history the checkpoint needs; every `replan_every`-th one
goes to a worker thread through a newest-wins slot (inference/schedule.py), so a callback never waits
for the model and nothing queues behind a running inference. The chunk is stamped with the observation
it was computed from, so the executor applies `ee_delta@1` against the state of that moment.

Lock-step simulation: with `lockstep_latency_s` > 0 a finished chunk is held until the (sim) clock has
reached its observation's stamp plus that latency, so an inference costs the same sim time on every
machine. Every observation is acknowledged in PolicyStatus.observation_stamp once the node is done with
it, chunk or not, which is what the bridge waits for on frames the policy passes over. The start of each
sim episode and subtask is acknowledged too (PolicyStatus.episode_id, subtask): the bridge sends no
further frame before, so no frame of the new subtask meets the old one's history or instruction; frames
stamped before the start (still in flight when it came) are passed over.

A managed (lifecycle) node: configure loads and warms up the checkpoint and starts the worker, activate starts
the chunks, deactivate stops them (the executor then holds, as when paused), cleanup unloads the model. With
`autostart` (the default) it configures and activates itself at start-up, and a checkpoint that cannot be loaded
is one line and exit code 2; without it, it waits unconfigured for a lifecycle manager or
`ros2 lifecycle set /policy configure`. PolicyStatus is published in every state.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass

import numpy as np
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import String
from std_srvs.srv import SetBool

from ssm_vla.action_space import get_action_space
from ssm_vla.config import ConfigError
from ssm_vla.interface import CAMERA_NAMES, STACK
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_msgs.msg import ActionChunk, EpisodeStatus, LatentPlan, Observation, PolicyStatus, StageTiming
from ssm_vla_msgs.srv import SetInstruction
from ssm_vla_ros import qos
from ssm_vla_ros.chunk_messages import chunk_message
from ssm_vla_policy.parameters import PolicyParameters
from ssm_vla_policy.inference.observations import ObservationError, frame_from_observation, stamp_ns
from ssm_vla_policy.inference.schedule import LatencyWindow, NewestSlot, ReplanSchedule
from ssm_vla_policy.inference.workspace import keep_in_workspace
from ssm_vla_ros.node_runtime import (
    ERROR,
    OK,
    WARN,
    DiagnosticsPublisher,
    NodeConfigError,
    declare_parameters,
    diagnostic_status,
    run_node,
    to_seconds,
)
from ssm_vla_policy.nodes.health import stream_status
from ssm_vla_policy.stream_monitor import StreamMonitor

DESCRIPTION = "SSM-VLA policy: observations in, action chunks, latent plans and VisualCoT frames out."


@dataclass
class _Job:
    epoch: int  # resets since start: a result of an older epoch is dropped
    history: list  # Frames, oldest first
    instruction: str
    stamp: object  # builtin_interfaces/Time of the newest observation
    arrived: float  # monotonic time the observation arrived
    seed: int  # the sim episode's seed (0 on a robot): with the time since its start it seeds the flow noise
    episode_start_ns: int


def _device(text: str) -> str:
    import torch

    if text == "cpu":
        return text
    if text == "cuda" or (text.startswith("cuda:") and text[5:].isdigit()):
        if not torch.cuda.is_available():
            raise NodeConfigError(f"device: {text!r} asked for, but torch sees no CUDA device")
        if text != "cuda" and int(text[5:]) >= torch.cuda.device_count():
            raise NodeConfigError(f"device: {text!r}, but torch sees {torch.cuda.device_count()} CUDA device(s)")
        return text
    raise NodeConfigError(f"device must be cpu, cuda or cuda:N, got {text!r}")


class PolicyNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__("policy")
        p = declare_parameters(self, PolicyParameters, "policy parameters")
        self._settings = p
        self._checkpoint, self._device = p.checkpoint, p.device
        self._publish_visual_cot = p.publish_visual_cot
        self._flow_noise, self._latency_s, self._instruction = p.flow_noise, p.lockstep_latency_s, p.instruction
        self._from_episode, status_period = p.instruction_from_episode, p.status_period_s
        self._max_observation_age_s = p.max_observation_age_s
        try:
            self._workspace = p.workspace()
        except ConfigError as exc:
            raise NodeConfigError(str(exc)) from None
        self._kinematics = PiperKinematics()
        self._rows_moved_into_workspace = 0
        self._device = _device(self._device)

        self._lock = threading.Lock()
        self._epoch = 0
        self._history: deque = deque()
        self._paused = False
        self._episode_id: int | None = None
        self._subtask: int | None = None
        self._episode_seed = self._episode_start_ns = 0
        self._segment_start_ns = 0  # stamp at which the current sim episode's current subtask began
        self._last_stamp_ns: int | None = None
        self._chunks = self._dropped = self._errors = self._passed_over = 0
        self._last_error = ""
        self._inference_ms = LatencyWindow()
        self._obs_to_chunk_ms = LatencyWindow()
        self._last_inference_s = self._observation_age_s = 0.0
        self._held: list = []  # finished results waiting for the lock-step clock: (release_ns, job, messages)
        self._policy = None
        self._spec = None
        self._policy_reset_pending = False  # the worker clears the policy's frame buffer before its next job
        self._acked = None  # stamp of the newest observation the node is done with
        self._chunk_stamp = None  # stamp of the newest observation answered with a chunk
        self._schedule = ReplanSchedule(1)
        self._slot: NewestSlot[_Job] = NewestSlot()
        self._active = False  # lifecycle state "active": chunks may be published
        self._state, self._message = PolicyStatus.STATE_IDLE, "unconfigured: configure loads the checkpoint"

        # Lifecycle publishers: nothing goes out on them unless the node is active.
        self._chunk_pub = self.create_lifecycle_publisher(ActionChunk, STACK.action_chunk, qos.COMMANDS)
        self._plan_pub = self.create_lifecycle_publisher(LatentPlan, STACK.latent_plan, qos.STATUS)
        self._status_pub = self.create_publisher(PolicyStatus, STACK.policy_status, qos.STATUS)
        self._cot_pubs = None
        if self._publish_visual_cot:
            self._cot_pubs = (self.create_lifecycle_publisher(Image, STACK.visual_cot_rgb, qos.STATUS),
                              self.create_lifecycle_publisher(Image, STACK.visual_cot_depth, qos.STATUS))

        self.create_subscription(Observation, STACK.observation, self._on_observation, qos.NEWEST_OBSERVATION)
        self.create_subscription(String, STACK.instruction, self._on_instruction_topic, qos.STATUS)
        self.create_subscription(EpisodeStatus, STACK.episode_status, self._on_episode_status, qos.STATUS)
        if self._latency_s > 0:
            self.create_subscription(Clock, "/clock", self._on_clock, qos.STATUS)
        self.create_service(SetInstruction, STACK.set_instruction_service, self._on_set_instruction)
        self.create_service(SetBool, STACK.pause_policy_service, self._on_pause)
        self.create_timer(status_period, self._publish_status)
        self._observations = StreamMonitor()
        self._diagnostics = DiagnosticsPublisher(self, self._collect_diagnostics)
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self._configure_error = ""
        if p.autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise NodeConfigError(self._configure_error or "configure failed")
            self.trigger_activate()
        else:
            self.get_logger().info("unconfigured (autostart false): waiting for the lifecycle transition configure")
        self._publish_status()

    # -- lifecycle ---------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._checkpoint:
            self._state, self._message = PolicyStatus.STATE_IDLE, "no checkpoint given: publishing no actions"
            self.get_logger().info(self._message)
            return TransitionCallbackReturn.SUCCESS
        self._state, self._message = PolicyStatus.STATE_LOADING, f"loading {self._checkpoint}"
        self._publish_status()
        try:
            self._load()
        except Exception as exc:  # noqa: BLE001 - rclpy would swallow it into a bare ERROR transition: say why
            known = isinstance(exc, NodeConfigError)
            self._configure_error = str(exc) if known else f"checkpoint {self._checkpoint!r}: loading failed: " \
                                                            f"{type(exc).__name__}: {exc}"
            self._state, self._message = PolicyStatus.STATE_ERROR, self._configure_error
            if not known:
                self.get_logger().error(traceback.format_exc())
            if not self._settings.autostart:  # with autostart the exit line says it
                self.get_logger().error(f"configure failed: {self._configure_error}")
            self._publish_status()
            return TransitionCallbackReturn.FAILURE
        self._stop = threading.Event()
        self._slot = NewestSlot()
        self._worker = threading.Thread(target=self._work, args=(self._slot, self._stop), name="policy-inference",
                                        daemon=True)
        self._worker.start()
        self._publish_status()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_activate(state)  # enables the lifecycle publishers
        with self._lock:
            self._active = True
        self.get_logger().info("active: publishing action chunks")
        self._publish_status()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            self._active = False
            self._drop_pending_locked()
        super().on_deactivate(state)
        self.get_logger().info("inactive: publishing no chunks (the executor holds)")
        self._publish_status()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_worker()
        with self._lock:
            self._policy, self._spec = None, None
            self._reset_locked("the checkpoint was unloaded (cleanup)")
        self._state, self._message = PolicyStatus.STATE_IDLE, "unconfigured: configure loads the checkpoint"
        self._publish_status()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            self._active = False
            self._drop_pending_locked()
        self._stop_worker()
        return TransitionCallbackReturn.SUCCESS

    def _stop_worker(self) -> None:
        self._stop.set()
        self._slot.close()
        if self._worker is not None and self._worker.is_alive():
            self._worker.join(5.0)
        self._worker = None

    # -- startup -----------------------------------------------------------------------------------
    def _load(self) -> None:
        import torch
        from ssm_vla.vla.config import VlaError
        from ssm_vla.vla.policy import Frame, Policy, read_deployment_spec

        p = self._settings
        replan_every, expected_size, observation_period = p.replan_every, p.camera_size, p.observation_period_s
        if p.threads:
            torch.set_num_threads(p.threads)
        try:
            spec = read_deployment_spec(self._checkpoint)
            expected = {}
            if expected_size:
                expected["camera_size"] = dict.fromkeys(spec.cameras, (expected_size, expected_size))
            if observation_period:
                expected["control_period_s"] = observation_period
            policy = Policy.load(self._checkpoint, device=self._device, expected=expected, compile=p.compile)
        except (VlaError, OSError) as exc:
            raise NodeConfigError(f"checkpoint {self._checkpoint!r}: {exc}") from None
        unknown = [c for c in spec.cameras if c not in CAMERA_NAMES]
        if unknown:
            raise NodeConfigError(f"checkpoint {self._checkpoint!r}: cameras {unknown} are not in the camera set "
                                  f"{list(CAMERA_NAMES)}")
        try:
            get_action_space(spec.action_space)
        except KeyError as exc:
            raise NodeConfigError(f"checkpoint {self._checkpoint!r}: action_space: {exc.args[0]}") from None
        if replan_every > spec.horizon:
            raise NodeConfigError(f"replan_every {replan_every} is longer than the checkpoint's chunk "
                                  f"({spec.horizon} steps): the arm would stop between chunks")
        self._schedule = ReplanSchedule(replan_every or max(1, spec.horizon // 2))
        # Warm-up: the first call allocates (and with `compile` compiles); do it before observations count.
        started = time.perf_counter()
        blank = Frame(0, {c: np.zeros((*spec.camera_size[c], 3), np.uint8) for c in spec.cameras},
                      np.zeros(policy.config.inputs.proprio_dim))
        policy.infer([blank], "warm up", predict_frame=self._publish_visual_cot)
        policy.reset()
        self._policy, self._spec = policy, spec
        self._state, self._message = PolicyStatus.STATE_READY, "ready: waiting for an instruction and observations"
        self.get_logger().info(
            f"loaded {policy.checkpoint} on {self._device} (warm-up {1e3 * (time.perf_counter() - started):.0f} ms): "
            f"cameras {list(spec.cameras)} at {spec.camera_size[spec.cameras[0]]}, history {spec.history}, "
            f"{spec.action_space} x {spec.horizon} every {spec.control_period_s} s, replanning every "
            f"{self._schedule.replan_every} observations")

    # -- inputs ------------------------------------------------------------------------------------
    def _on_observation(self, msg: Observation) -> None:
        arrived = time.monotonic()
        self._observations.tick(arrived)
        if self._policy is None:
            return
        stamp = stamp_ns(msg.header.stamp)
        with self._lock:
            if stamp < self._segment_start_ns:  # taken before this subtask began: in flight across the switch
                self._passed_over += 1
                self._acknowledge(msg.header.stamp)
                return
            if self._last_stamp_ns is not None and stamp < self._last_stamp_ns:
                self._reset_locked("observations went back in time (a restarted sim or a looping bag)")
            self._last_stamp_ns = stamp
            instruction = self._instruction or msg.instruction.strip()
            if self._paused or not self._active or not instruction:
                self._passed_over += 1
                self._acknowledge(msg.header.stamp)
                return
            try:
                frame = frame_from_observation(msg, self._spec.cameras, self._spec.camera_size)
                if self._history and self._history[-1].stamp_ns == frame.stamp_ns:
                    # The same observation again (a lock-step sim re-sends its frame while it waits for the answer):
                    # say again what the node is done with, which is not this frame while its chunk is still being
                    # computed. Acknowledging it here let the sim step on before the chunk existed, and the chunk
                    # then took effect at a tick that depended on the machine's load (RELIABILITY finding 18).
                    self._publish_status()
                    return
            except ObservationError as exc:
                self._error_locked(f"observation at {to_seconds(msg.header.stamp):.3f} s refused: {exc}")
                self._acknowledge(msg.header.stamp)
                return
            self._history.append(frame)
            while len(self._history) > self._spec.history:
                self._history.popleft()
            if not self._schedule.due():
                self._passed_over += 1
                self._acknowledge(msg.header.stamp)
                return
            job = _Job(self._epoch, list(self._history), instruction, msg.header.stamp, arrived, self._episode_seed,
                       self._episode_start_ns)
        if self._slot.put(job) is not None:
            with self._lock:
                self._dropped += 1

    def _on_instruction_topic(self, msg: String) -> None:
        if self._from_episode:
            # Its arrival depends on the machine's load: acting on it would make a lock-step run unrepeatable.
            self.get_logger().warn("instruction_from_episode: ignoring the instruction topic (the sim episode "
                                   "says what to do)", throttle_duration_sec=10.0)
            return
        self._set_instruction(msg.data)

    def _on_set_instruction(self, request: SetInstruction.Request, response: SetInstruction.Response):
        if self._from_episode:
            response.success = False
            response.message = "instruction_from_episode is set: the sim episode says what to do"
            return response
        self._set_instruction(request.instruction)
        response.success = True
        response.message = f"instruction set to {request.instruction!r}" if request.instruction else "instruction cleared"
        return response

    def _set_instruction(self, text: str) -> None:
        text = text.strip()
        with self._lock:
            if text != self._instruction:
                self._instruction = text
                self._reset_locked(f"new instruction {text!r}")
        self._publish_status()

    def _on_episode_status(self, msg: EpisodeStatus) -> None:
        said = msg.instruction.strip()
        with self._lock:
            new_episode = msg.episode_id != self._episode_id
            if new_episode or msg.current_subtask != self._subtask:
                self._segment_start_ns = stamp_ns(msg.header.stamp)
            if self._episode_id is not None and new_episode:
                self._reset_locked(f"sim episode {msg.episode_id} started")
            elif self._from_episode and said != self._instruction:
                self._reset_locked(f"subtask {msg.current_subtask + 1}: {said!r}")
            if self._from_episode:
                self._instruction = said
            self._episode_id, self._subtask, self._episode_seed = msg.episode_id, msg.current_subtask, int(msg.seed)
            self._episode_start_ns = stamp_ns(msg.header.stamp) - round(msg.elapsed_s * 1e9)
        # The acknowledgement a lock-step bridge waits for; also for a status it sends again while it waits
        # (the timer runs on sim time, which stands still meanwhile).
        self._publish_status()
    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        with self._lock:
            self._paused = bool(request.data)
            self._drop_pending_locked()
        response.success = True
        response.message = "paused: no chunks (the executor holds)" if request.data else "resumed"
        self.get_logger().info(response.message)
        self._publish_status()
        return response

    def _drop_pending_locked(self) -> None:
        """Nothing waiting or under way is published: pause, deactivate."""
        self._slot.clear()
        self._held.clear()
        self._epoch += 1  # an inference under way publishes nothing

    def _reset_locked(self, why: str) -> None:
        self._epoch += 1
        self._history.clear()
        self._schedule.reset()
        self._slot.clear()
        self._held.clear()
        self._policy_reset_pending = True
        self.get_logger().info(f"history cleared: {why}")

    def _error_locked(self, message: str) -> None:
        self._errors += 1
        self._last_error = message
        self.get_logger().error(message, throttle_duration_sec=1.0)

    # -- the worker --------------------------------------------------------------------------------
    def _work(self, slot: NewestSlot, stop: threading.Event) -> None:
        from ssm_vla.vla.config import VlaError

        while not stop.is_set():
            job = slot.take(timeout_s=0.2)
            if job is None:
                continue
            with self._lock:
                if job.epoch != self._epoch:
                    continue
                if self._policy_reset_pending:
                    self._policy.reset()  # the feature ring buffer of the last episode
                    self._policy_reset_pending = False
            started = time.monotonic()
            try:
                result = self._policy.infer(job.history, job.instruction, predict_frame=self._publish_visual_cot,
                                            noise=self._noise(job))
            except VlaError as exc:
                with self._lock:
                    self._error_locked(f"no chunk for the observation at {to_seconds(job.stamp):.3f} s: {exc}")
                    self._acknowledge(job.stamp)
                continue
            except Exception as exc:  # noqa: BLE001 - a model bug must not kill the node silently: say it, hold
                with self._lock:
                    self._error_locked(f"inference failed at {to_seconds(job.stamp):.3f} s: "
                                       f"{type(exc).__name__}: {exc}")
                    self._acknowledge(job.stamp)
                continue
            result.actions, moved = keep_in_workspace(result.actions, result.action_space, job.history[-1].proprio[:6],
                                                      self._kinematics, self._workspace)
            ready = time.monotonic()
            with self._lock:
                self._rows_moved_into_workspace += moved
                if job.epoch != self._epoch:
                    continue  # reset or paused meanwhile
                result.timings_ms = {"wait": 1e3 * (started - job.arrived), **result.timings_ms}
                self._inference_ms.add(result.timings_ms["total"])
                self._obs_to_chunk_ms.add(1e3 * (ready - job.arrived))
                self._last_inference_s = result.timings_ms["total"] / 1e3
                self._observation_age_s = ready - job.arrived
                messages = self._messages(result, job)
                if self._latency_s > 0:
                    release = stamp_ns(job.stamp) + round(self._latency_s * 1e9)
                    if self.get_clock().now().nanoseconds < release:
                        self._held.append((release, job, messages))
                        continue
                self._publish_locked(job, messages)

    def _noise(self, job: _Job):
        """The flow head's starting noise, drawn from (episode seed, ms since the episode started): a rerun of a
        sim episode draws the same noise whatever ran before it."""
        import torch

        since_ms = max(0, round((stamp_ns(job.stamp) - job.episode_start_ns) / 1e6))
        shape = (1, self._spec.horizon, self._spec.action_dim)
        if self._flow_noise == "zero":
            return torch.zeros(shape)
        rng = np.random.default_rng([job.seed, since_ms])
        return torch.from_numpy(rng.standard_normal(shape).astype(np.float32))

    def _on_clock(self, msg: Clock) -> None:
        now = stamp_ns(msg.clock)
        with self._lock:
            due = [h for h in self._held if h[0] <= now]
            self._held = [h for h in self._held if h[0] > now]
            for _, job, messages in due:
                self._publish_locked(job, messages)

    def _messages(self, result, job: _Job) -> list:
        chunk = chunk_message(result.actions, result.action_space, result.control_period_s, job.stamp)
        chunk.timing = [StageTiming(stage=name, duration_s=ms / 1e3) for name, ms in result.timings_ms.items()
                        if name != "total"]
        out = [(self._chunk_pub, chunk)]
        if result.tokens is not None:
            lam = self._spec.lam or {}
            plan = LatentPlan(codebook_id=str(lam.get("codebook_id", "")),
                              codebook_size=int(self._policy.config.latent.codebook_size),
                              num_keyframes=int(result.tokens.shape[0]), keyframe_stride=int(lam.get("stride", 0)),
                              tokens_per_keyframe=int(result.tokens.shape[1]),
                              tokens=[int(t) for t in result.tokens.ravel()],
                              token_probability=[float(p) for p in result.token_probs.ravel()])
            plan.header.stamp, plan.header.frame_id = job.stamp, "base_link"
            out.append((self._plan_pub, plan))
        if self._cot_pubs is not None and result.frame_rgb is not None:
            frame_id = f"{self._spec.vision_camera}_camera_optical_frame"
            rgb = result.frame_rgb
            image = Image(height=rgb.shape[0], width=rgb.shape[1], encoding="rgb8", step=3 * rgb.shape[1],
                          data=rgb.tobytes())
            image.header.stamp, image.header.frame_id = job.stamp, frame_id
            out.append((self._cot_pubs[0], image))
            if result.frame_depth is not None:
                depth = np.ascontiguousarray(result.frame_depth, dtype="<f4")
                image = Image(height=depth.shape[0], width=depth.shape[1], encoding="32FC1", step=4 * depth.shape[1],
                              data=depth.tobytes())
                image.header.stamp, image.header.frame_id = job.stamp, frame_id
                out.append((self._cot_pubs[1], image))
        return out

    def _publish_locked(self, job: _Job, messages: list) -> None:
        for publisher, message in messages:
            publisher.publish(message)
        self._chunks += 1
        self._chunk_stamp = job.stamp
        if self._state != PolicyStatus.STATE_RUNNING or self._last_error:
            self._state, self._message, self._last_error = PolicyStatus.STATE_RUNNING, "publishing action chunks", ""
        self._acknowledge(job.stamp)

    # -- outputs -----------------------------------------------------------------------------------
    def _acknowledge(self, stamp) -> None:
        self._acked = stamp
        self._publish_status()

    def _status_state(self) -> tuple[int, str]:
        if self._policy is None:
            return self._state, self._message
        if not self._active:
            return PolicyStatus.STATE_PAUSED, "inactive (lifecycle): publishing no chunks; activate starts them"
        if self._paused:
            return PolicyStatus.STATE_PAUSED, "paused: publishing no chunks"
        if self._last_error:
            return PolicyStatus.STATE_ERROR, self._last_error
        if not (self._instruction or self._chunks):
            return PolicyStatus.STATE_READY, "ready: waiting for an instruction (topic, service or observations)"
        return self._state, self._message

    def _publish_status(self) -> None:
        state, message = self._status_state()
        msg = PolicyStatus(state=state, checkpoint=self._checkpoint, device=self._device,
                           instruction=self._instruction, chunks_published=self._chunks,
                           last_inference_s=float(self._last_inference_s),
                           observation_age_s=float(self._observation_age_s), message=message)
        if self._acked is not None:
            msg.observation_stamp = self._acked
        if self._chunk_stamp is not None:
            msg.chunk_stamp = self._chunk_stamp
        if self._episode_id is not None:
            msg.episode_id, msg.subtask = int(self._episode_id), int(self._subtask)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    def _collect_diagnostics(self):
        state, message = self._status_state()
        level = ERROR if state == PolicyStatus.STATE_ERROR else OK
        model = diagnostic_status(level, "policy: model", message, {"checkpoint": self._checkpoint,
                                                                    "device": self._device})
        with self._lock:
            values = {"chunks_published": self._chunks, "observations_dropped": self._dropped,
                      "rows_moved_into_workspace": self._rows_moved_into_workspace,
                      "observations_passed_over": self._passed_over, "errors": self._errors,
                      "replan_every": self._schedule.replan_every}
        for name, window in (("inference", self._inference_ms), ("observation_to_chunk", self._obs_to_chunk_ms)):
            figures = window.percentiles()
            for key in ("p50_ms", "p99_ms"):
                if key in figures:
                    values[f"{name}_{key}"] = f"{figures[key]:.1f}"
        inference = diagnostic_status(WARN if self._errors else OK, "policy: inference",
                                      self._last_error or f"{self._chunks} chunks published", values)
        observations = stream_status(
            "policy: observations", self._observations.health(time.monotonic()), self._max_observation_age_s
        )
        return [model, inference, observations]

    def destroy_node(self) -> None:
        self._stop_worker()
        super().destroy_node()


def main(argv=None) -> int:
    # torch and the model code before the node is on the graph: a test or a launch file that sees it may SIGINT it
    return run_node(PolicyNode, DESCRIPTION, argv, heavy_imports=("torch", "ssm_vla.vla.policy"))
