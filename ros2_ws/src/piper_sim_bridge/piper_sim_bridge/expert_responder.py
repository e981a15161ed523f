"""The bridge's expert mode over ROS: Observation in, the expert's ActionChunk out.

With `expert_policy:=true` the bridge answers every Observation the way a policy node does
(subscribe to `observation`, publish `action_chunk` stamped with the observation's stamp), so
`ssm-vla collect` records demonstrations through the same observation -> chunk -> executor path a
learned policy uses. Its state (running, finished, failed with the reason) goes out at once when it changes, typed
in the bridge's SimStatus (for `collect`) and on /diagnostics as "sim_bridge: expert" (for people).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from rclpy.node import Node

from piper_sim_bridge.episodes import EpisodeRun
from piper_sim_bridge.expert_policy import FAILED, FINISHED, ExpertPolicy
from ssm_vla.action_space import get_action_space
from ssm_vla.interface import ARM_JOINT_NAMES, STACK, joint_positions
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_msgs.msg import ActionChunk, Observation, SimStatus, StageTiming
from ssm_vla_ros import qos
from ssm_vla_ros.chunk_messages import chunk_message
from ssm_vla_ros.node_runtime import ERROR, OK, NodeConfigError, diagnostic_status, to_seconds

DIAGNOSTIC_NAME = "sim_bridge: expert"


class ExpertResponder:
    def __init__(self, node: Node, lock: threading.RLock, control_hz: float,
                 report: Callable[[], None], space: str, horizon: int, period_s: float):
        """`space`, `horizon`, `period_s`: the bridge's expert_* parameters (piper_sim_bridge/parameters.py);
        `report`: publishes the bridge's status (SimStatus and /diagnostics), called when the expert's state changes."""
        self._node = node
        self._lock = lock
        self._control_hz = control_hz
        self._report = report
        self._horizon = horizon
        try:
            self._space = get_action_space(space)
        except KeyError as exc:
            raise NodeConfigError(f"expert_action_space: {exc.args[0]}") from None
        self._period_ticks = round(period_s * control_hz)
        if self._period_ticks < 1 or abs(self._period_ticks / control_hz - period_s) > 1e-9 or self._horizon < 1:
            raise NodeConfigError(f"expert_period_s must be a positive multiple of 1/{control_hz:g} s and "
                                  f"expert_horizon positive; got {period_s} s and {self._horizon}")
        self._kinematics = PiperKinematics()
        self._policy: ExpertPolicy | None = None
        self._start_tick = 0
        self._episode_id = 0
        self._answered = 0
        self._reported_state = ""
        self._pub = node.create_publisher(ActionChunk, STACK.action_chunk, qos.COMMANDS)
        node.create_subscription(Observation, STACK.observation, self._on_observation, qos.OBSERVATIONS)

    def new_episode(self, run: EpisodeRun, episode_id: int) -> None:
        """Called (under the bridge's lock) after every reset."""
        self._policy = ExpertPolicy(run, self._space.name, self._horizon, self._period_ticks, self._kinematics)
        self._start_tick, self._episode_id, self._answered = run.start_tick, episode_id, 0
        self._reported_state = self._policy.state
        self._report()

    def _on_observation(self, msg: Observation) -> None:
        tick = round(to_seconds(msg.header.stamp) * self._control_hz)
        started = time.perf_counter()
        with self._lock:
            policy = self._policy
            if policy is None or tick < self._start_tick:  # from before the latest reset
                return
            try:
                chunk = policy.chunk(tick, joint_positions(msg.joint_state, ARM_JOINT_NAMES))
            except ValueError as exc:  # a JointStateError among them
                self._node.get_logger().error(f"expert: bad observation at {tick / self._control_hz:.3f} s: {exc}")
                return
            self._answered += 1
            state = policy.state
        out = chunk_message(chunk.actions, self._space.name, self._period_ticks / self._control_hz, msg.header.stamp)
        out.timing = [StageTiming(stage="scripted_expert", duration_s=time.perf_counter() - started)]
        self._pub.publish(out)
        if state != self._reported_state:
            self._reported_state = state
            self._report()

    def sim_status_fields(self) -> dict:
        """The expert_* fields of SimStatus: the one account of the expert's state, which status() words for
        /diagnostics."""
        policy = self._policy
        if policy is None:
            return {"expert_state": SimStatus.EXPERT_WAITING}
        state = {FAILED: SimStatus.EXPERT_FAILED, FINISHED: SimStatus.EXPERT_FINISHED}.get(
            policy.state, SimStatus.EXPERT_RUNNING)
        return {"expert_state": state, "expert_episode_id": self._episode_id, "expert_subtask": policy.subtask + 1,
                "expert_chunks": self._answered, "expert_message": policy.reason if state == SimStatus.EXPERT_FAILED
                else ""}

    def status(self):
        fields = self.sim_status_fields()
        state = fields["expert_state"]
        if state == SimStatus.EXPERT_WAITING:
            return diagnostic_status(OK, DIAGNOSTIC_NAME, "waiting for the first episode")
        values = {"episode": fields["expert_episode_id"], "subtask": fields["expert_subtask"],
                  "chunks": fields["expert_chunks"], "action_space": self._space.name}
        if state == SimStatus.EXPERT_FAILED:
            return diagnostic_status(ERROR, DIAGNOSTIC_NAME, f"failed: {fields['expert_message']}", values)
        message = "finished" if state == SimStatus.EXPERT_FINISHED else "running"
        return diagnostic_status(OK, DIAGNOSTIC_NAME, message, values)
