"""Demonstration collection in the sim: one bag per episode, through the whole graph.

The graph (started by `ssm-vla collect`): sim bridge in lock-step with its scripted expert
answering observations, camera ingest, executor, recorder. This module is the operator: for each
planned episode it clears the instruction, starts a recording, resets the sim, relays each
subtask's instruction to camera ingest, waits until the episode succeeds (plus a short tail) or the
expert gives up or time runs out, and stops the recording with the outcome. Failed episodes are
kept and marked, never dropped.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ssm_vla.interface import STACK
from ssm_vla.tasks.planning import PlannedEpisode
from ssm_vla_msgs.msg import SimStatus
from ssm_vla_msgs.srv import StartRecording, StopRecording
from ssm_vla_policy.graph_operator import GraphOperator, OperatorError
from ssm_vla_ros import qos


@dataclass(frozen=True)
class CollectLimits:
    sim_s_per_task: float = 30.0  # an expert needs 5-10 s of sim time per task
    tail_s: float = 0.5  # sim seconds recorded after success: released objects settle
    wall_s_per_task: float = 180.0  # lock-step runs about as fast as real time on 2 cores
    service_timeout_s: float = 30.0


@dataclass
class EpisodeOutcome:
    episode: PlannedEpisode
    success: bool
    reason: str  # why it failed ("" on success)
    bag: str
    messages: int
    sim_s: float
    wall_s: float
    subtasks_done: list[bool] = field(default_factory=list)


CollectionError = OperatorError  # the graph cannot collect: the reason, for one line


class Collector(GraphOperator):
    """Drives episodes through a running collection graph, from a node of its own."""

    def __init__(self, source: str, action_space: str, control_period_s: float, limits: CollectLimits | None = None,
                 stop: threading.Event | None = None, domain_id: int | None = None):
        self.limits = limits or CollectLimits()
        super().__init__("ssm_vla_collect", self.limits.service_timeout_s, stop, domain_id)
        self.source, self.action_space, self.control_period_s = source, action_space, control_period_s
        self._start = self.node.create_client(StartRecording, STACK.start_recording_service)
        self._stop = self.node.create_client(StopRecording, STACK.stop_recording_service)
        self.sim_status: SimStatus | None = None  # the newest
        self.node.create_subscription(SimStatus, STACK.sim_status, self._on_sim_status, qos.STATUS_BUFFERED)

    def _on_sim_status(self, msg: SimStatus) -> None:
        self.sim_status = msg

    def _expert_failure(self, episode_id: int) -> str | None:
        """Why the scripted expert gave up on this episode; None while it has not."""
        status = self.sim_status
        if status is None or status.expert_episode_id != episode_id or status.expert_state != SimStatus.EXPERT_FAILED:
            return None
        return status.expert_message or "failed (no reason given)"

    def wait_until_ready(self, timeout_s: float = 60.0) -> None:
        self.wait_for_services((self.reset_client, self._start, self._stop), timeout_s)

    # -- one episode ------------------------------------------------------------------------------
    def run(self, episode: PlannedEpisode, extra: dict | None = None) -> EpisodeOutcome:
        started = time.monotonic()
        self.say("")  # no instruction of the previous episode leaks into this one
        start = StartRecording.Request(
            tasks=list(episode.tasks), instructions=list(episode.instructions), seed=episode.seed,
            variant=episode.variant, source=self.source, action_space=self.action_space,
            control_period_s=self.control_period_s, extra_json=json.dumps(extra or {}))
        started_rec = self.call(self._start, start, "start recording")
        if not started_rec.success:
            raise CollectionError(f"the recorder refused to start: {started_rec.message}")
        try:
            first = self.reset(episode.tasks, episode.seed, episode.variant)
            success, reason, status = self._watch(first.episode_id, first.instruction, len(episode.tasks), started)
        except BaseException:
            self.call(self._stop, StopRecording.Request(outcome=StopRecording.Request.OUTCOME_FAILURE,
                                                         failure_reason="collection interrupted"), "stop recording")
            raise
        estop = self.release_estop()  # latched, it would freeze the arm for every later episode
        if estop:
            reason = f"{reason}; the executor's e-stop was latched ({estop})" if reason else \
                f"the executor's e-stop was latched ({estop})"
        outcome = StopRecording.Request.OUTCOME_SUCCESS if success else StopRecording.Request.OUTCOME_FAILURE
        stopped = self.call(self._stop, StopRecording.Request(outcome=outcome, failure_reason=reason),
                             "stop recording")
        if not stopped.success:
            raise CollectionError(f"the recorder could not close the bag: {stopped.message}")
        return EpisodeOutcome(episode, success, reason, stopped.bag_path, int(stopped.messages_written),
                              status.elapsed_s if status else 0.0, time.monotonic() - started,
                              list(status.subtask_done) if status else [])

    def _watch(self, episode_id: int, instruction: str, n_tasks: int, started: float):
        self.say(instruction)
        said = instruction
        sim_limit = self.limits.sim_s_per_task * n_tasks
        wall_limit = self.limits.wall_s_per_task * n_tasks
        success_at: float | None = None
        status = None
        while True:
            self.spin(0.05)
            if self.stop.is_set():
                raise KeyboardInterrupt
            if self.status is not None and self.status.episode_id == episode_id:
                status = self.status
                if status.instruction and status.instruction != said:  # the next subtask of a chain
                    said = status.instruction
                    self.say(said)
                if status.success and success_at is None:
                    success_at = status.elapsed_s
                if success_at is not None and status.elapsed_s >= success_at + self.limits.tail_s:
                    return True, "", status
                if status.elapsed_s > sim_limit:
                    return False, f"not done after {sim_limit:.0f} s of sim time", status
            failure = self._expert_failure(episode_id)
            if failure is not None and success_at is None:
                return False, f"expert failed: {failure}", status
            if time.monotonic() - started > wall_limit:
                return False, f"not done after {wall_limit:.0f} s of wall time (is the graph stuck?)", status


def collect(episodes: list[PlannedEpisode], collector: Collector,
            on_episode: Callable[[EpisodeOutcome], None] = lambda _: None) -> list[EpisodeOutcome]:
    outcomes = []
    for episode in episodes:
        outcome = collector.run(episode)
        outcomes.append(outcome)
        on_episode(outcome)
    return outcomes
