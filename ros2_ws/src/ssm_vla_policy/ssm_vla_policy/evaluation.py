"""Closed-loop evaluation in the sim: the CALVIN protocol on our task suite, through the real node graph.

The graph (started by `ssm-vla eval`): sim bridge in lock-step, camera ingest, executor, and the policy
node (or the bridge's scripted expert, the harness's own check). This module is the operator: per chain
it resets the sim to the chain's seeded start with the chain's instructions (the episode announces each
as its subtask starts, and the policy takes it from there), and watches the bridge's episode status. A subtask succeeds when the suite's predicate holds (the bridge judges, and
starts the next subtask from the scene as it is); it fails when its time limit (sim seconds since it
started) passes, and the chain ends there.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ssm_vla.interface import STACK
from ssm_vla.tasks.planning import PlannedEpisode
from sensor_msgs.msg import Image
from ssm_vla_msgs.msg import ActionChunk, LatentPlan, Observation, PolicyStatus
from ssm_vla_ros import qos
from ssm_vla_policy.eval_report import RolloutFrame
from ssm_vla_policy.eval_results import ChainResult, SubtaskResult
from ssm_vla_policy.eval_trace import TraceWriter, chunk_parts, observation_parts
from ssm_vla_policy.graph_operator import GraphOperator, OperatorError
from ssm_vla_policy.inference.observations import rgb_array, stamp_ns

if TYPE_CHECKING:
    from ssm_vla_policy.supervisor import Supervisor

EXECUTOR_SAFETY = "executor: safety"  # diagnostics status with the executor's hold counters
SIM_COMMANDS = "sim_bridge: commands"  # diagnostics status saying whether the (simulated) arm is enabled


@dataclass(frozen=True)
class EvalLimits:
    sim_s_per_subtask: float = 20.0  # the expert needs at most 9.3 s of sim time per subtask in chains
    wall_s_per_subtask: float = 300.0  # lock-step with a policy runs at about 0.5-1x real time on 2 cores
    # Lock-step sim time moves on only when the graph answers each tick; a graph that stops answering (a node that
    # deliberately sends nothing) would hold the chain, and every chain after it, until the wall limit above. After
    # this long with no progress the subtask fails as stalled (reported apart) and the next chain's reset frees it.
    stall_wall_s: float = 120.0
    service_timeout_s: float = 30.0


def plan_chains(count: int, chain_length: int, variant: str, seed: int, tasks: Sequence[str] = (),
                instructions: Mapping[str, Sequence[str]] | None = None) -> list[PlannedEpisode]:
    """The chains to run. chain_length 1 with `tasks`: `count` episodes of each task (single-task rates).
    Otherwise `count` chains drawn with the suite's fact rules. Seeds count up from `seed`; `instructions`
    ({task: [phrasing, ...]}) replaces the suite's templates (one is drawn per subtask from the seed)."""
    from ssm_vla.tasks.planning import plan_episode
    from ssm_vla.tasks.suite import load_suite

    suite = load_suite()
    if tasks and chain_length != 1:
        raise ValueError("--tasks picks single tasks: use it with --chain-length 1")
    unknown = [t for t in tasks if t not in suite.tasks]
    if unknown:
        raise ValueError(f"unknown task(s) {unknown}; the suite has {', '.join(suite.tasks)}")
    missing = [t for t in (instructions or {}) if t not in suite.tasks]
    if missing:
        raise ValueError(f"instructions for unknown task(s) {missing}; the suite has {', '.join(suite.tasks)}")
    wanted = [[t] for _ in range(count) for t in tasks] if tasks else [[] for _ in range(count)]
    chains = []
    for i, chain_tasks in enumerate(wanted):
        spec = plan_episode(suite, chain_tasks, seed + i, variant, chain_length)
        said = list(spec.instructions)
        if instructions:
            rng = np.random.default_rng([seed + i, 7])
            said = [str(rng.choice(list(instructions[t]))) if t in instructions else s
                    for t, s in zip(spec.tasks, said)]
        chains.append(PlannedEpisode(spec.tasks, seed + i, variant, tuple(said)))
    return chains


@dataclass
class RunFigures:
    """What the harness measured of the graph while it ran (beyond success)."""

    chunk_latency_ms: list[float] = field(default_factory=list)  # observation -> chunk ready, per chunk
    stage_ms: dict[str, list[float]] = field(default_factory=dict)  # the same, per stage (wait, encode, ...)
    late_chunk_holds: int = 0
    holds: int = 0

    def latency(self) -> dict:
        if not self.chunk_latency_ms:
            return {"latency_p50_ms": None, "latency_p99_ms": None, "chunks": 0}
        values = np.array(self.chunk_latency_ms)
        return {"latency_p50_ms": round(float(np.percentile(values, 50)), 2),
                "latency_p99_ms": round(float(np.percentile(values, 99)), 2), "chunks": len(values),
                "stage_p50_ms": {k: round(float(np.median(v)), 2) for k, v in self.stage_ms.items()}}


def merge_figures(parts: Sequence[RunFigures]) -> RunFigures:
    merged = RunFigures()
    for part in parts:
        merged.chunk_latency_ms += part.chunk_latency_ms
        for stage, values in part.stage_ms.items():
            merged.stage_ms.setdefault(stage, []).extend(values)
        merged.late_chunk_holds += part.late_chunk_holds
        merged.holds += part.holds
    return merged


class Evaluator(GraphOperator):
    def __init__(self, limits: EvalLimits | None = None, stop: threading.Event | None = None, policy: bool = True,
                 capture: bool = False, domain_id: int | None = None, trace_dir: Path | None = None):
        self.limits = limits or EvalLimits()
        super().__init__("ssm_vla_eval", self.limits.service_timeout_s, stop, domain_id)
        self.figures = RunFigures()
        self._frames: list[RolloutFrame] = []  # of the subtask under way, when capturing
        self._capture_from_ns: int | None = None  # episode time 0 of the subtask under way
        self._cot = self._plan = None
        self._trace = TraceWriter(trace_dir) if trace_dir is not None else None
        if capture or self._trace is not None:
            self.node.create_subscription(Observation, STACK.observation, self._on_observation, qos.OBSERVATIONS)
        if capture:
            self.node.create_subscription(Image, STACK.visual_cot_rgb, self._on_cot, qos.STATUS)
            self.node.create_subscription(LatentPlan, STACK.latent_plan, self._on_plan, qos.STATUS)
        self._counting = False
        self._wait_for_policy = policy
        self.policy_status: PolicyStatus | None = None
        self.node.create_subscription(ActionChunk, STACK.action_chunk, self._on_chunk, qos.STATUS_BUFFERED)
        self.node.create_subscription(PolicyStatus, STACK.policy_status, self._on_policy_status, qos.STATUS_BUFFERED)

    def _on_policy_status(self, msg: PolicyStatus) -> None:
        self.policy_status = msg

    # -- rollout capture (for the report) -------------------------------------------------------------
    def _on_observation(self, msg: Observation) -> None:
        if self._trace is not None:
            self._trace.record("observation", stamp_ns(msg.header.stamp), observation_parts(msg))
        if self._capture_from_ns is None:
            return
        scene = next((c for c in msg.cameras if c.name == "scene"), None)
        if scene is None:
            return
        try:
            rgb = rgb_array(scene.rgb, "scene")
        except ValueError:
            return
        since = (stamp_ns(msg.header.stamp) - self._capture_from_ns) / 1e9
        tokens, per = self._plan if self._plan else (None, 4)
        self._frames.append(RolloutFrame(round(since, 3), rgb, self._cot, tokens, per))

    def _on_cot(self, msg: Image) -> None:
        try:
            self._cot = rgb_array(msg, "visual_cot")
        except ValueError:
            self._cot = None

    def _on_plan(self, msg: LatentPlan) -> None:
        self._plan = (tuple(int(t) for t in msg.tokens), int(msg.tokens_per_keyframe) or 4)

    def _start_capture(self, status, subtask_start_s: float) -> None:
        start = stamp_ns(status.header.stamp) - round((status.elapsed_s - subtask_start_s) * 1e9)
        self._frames, self._capture_from_ns, self._cot, self._plan = [], start, None, None

    def _take_frames(self) -> list[RolloutFrame]:
        frames, self._frames = self._frames, []
        return frames

    def _on_chunk(self, msg: ActionChunk) -> None:
        if self._trace is not None:
            self._trace.record("chunk", stamp_ns(msg.header.stamp), chunk_parts(msg))
        if self._counting:
            self.figures.chunk_latency_ms.append(1e3 * sum(t.duration_s for t in msg.timing))
            for t in msg.timing:
                self.figures.stage_ms.setdefault(t.stage, []).append(1e3 * t.duration_s)

    def _counter(self, key: str) -> int:
        return int(self.diagnostic_value(EXECUTOR_SAFETY, key, "0") or 0)

    def wait_until_ready(self, timeout_s: float = 120.0) -> None:
        """The sim's reset service, the policy loaded, and the arm enabled: the first episode must not start
        before. The executor enables the driver once (auto_enable) and the driver then closes the gripper; landing
        inside an evaluated episode, at a tick that depends on the machine's load, that would change the run."""
        deadline = time.monotonic() + timeout_s
        self.wait_for_services((self.reset_client,), timeout_s)
        ready = (PolicyStatus.STATE_READY, PolicyStatus.STATE_RUNNING)
        while self._wait_for_policy and (self.policy_status is None or self.policy_status.state not in ready):
            if self.policy_status is not None and self.policy_status.state == PolicyStatus.STATE_ERROR:
                raise OperatorError(f"the policy node cannot run: {self.policy_status.message}")
            if time.monotonic() > deadline or self.stop.is_set():
                raise OperatorError(f"the policy node was not ready within {timeout_s:.0f} s")
            self.spin(0.1)
        while self.diagnostic_value(SIM_COMMANDS, "enabled") != "true":
            if time.monotonic() > deadline or self.stop.is_set():
                raise OperatorError(f"the arm was not enabled within {timeout_s:.0f} s (the executor's auto_enable)")
            self.spin(0.1)
        self.wait_for_services((self.release_client,), max(1.0, deadline - time.monotonic()))

    def run(self, chain: PlannedEpisode,
            on_subtask: Callable[[SubtaskResult, list[RolloutFrame]], None] = lambda *_: None) -> ChainResult:
        """One chain; on_subtask(result, frames) after each subtask (frames: empty unless capturing)."""
        started = time.monotonic()
        result = ChainResult(chain.seed, chain.tasks)
        # The episode carries the instructions: the policy (instruction_from_episode) takes each from
        # episode_status at the sim tick its subtask starts. Said on a topic, its arrival would depend
        # on the machine's load, and so would the run.
        first = self.reset(chain.tasks, chain.seed, chain.variant, chain.instructions)
        episode = first.episode_id
        late0, holds0 = self._counter("late_chunk_holds"), self._counter("holds")
        self._counting = True
        limit = self.limits.sim_s_per_subtask
        try:
            current, subtask_start, elapsed = 0, float(first.elapsed_s), float(first.elapsed_s)
            progressed = time.monotonic()
            self._start_capture(first, subtask_start)
            if self._trace is not None:
                self._trace.start(chain.seed, stamp_ns(first.header.stamp) - round(float(first.elapsed_s) * 1e9))
            while current < len(chain.tasks):
                self.spin(0.05)
                if self.stop.is_set():
                    raise KeyboardInterrupt
                if time.monotonic() - progressed > self.limits.stall_wall_s:
                    self.node.get_logger().error(
                        f"chain seed {chain.seed}: sim time stuck at {elapsed:.3f} s of episode {episode} for "
                        f"{self.limits.stall_wall_s:.0f} s of wall time: subtask {current + 1} fails as stalled "
                        "(see the executor's and the bridge's logs)")
                    sub = SubtaskResult(chain.tasks[current], chain.instructions[current], False,
                                        round(elapsed - subtask_start, 3), stalled=True)
                    result.subtasks.append(sub)
                    on_subtask(sub, self._take_frames())
                    break
                while self.statuses and current < len(chain.tasks):  # each status in order: sim times exact
                    status = self.statuses.popleft()
                    if status.episode_id != episode:
                        continue
                    if float(status.elapsed_s) > elapsed:
                        elapsed, progressed = float(status.elapsed_s), time.monotonic()
                    spent = float(status.elapsed_s) - subtask_start
                    if spent > limit + 1e-9:  # the limit passed before (or as) the subtask was done
                        sub = SubtaskResult(chain.tasks[current], chain.instructions[current], False, limit)
                        result.subtasks.append(sub)
                        on_subtask(sub, self._take_frames())
                        current = len(chain.tasks)
                        break
                    if int(status.current_subtask) > current:  # done: the bridge moved on to the next subtask
                        sub = SubtaskResult(chain.tasks[current], chain.instructions[current], True, round(spent, 3))
                        result.subtasks.append(sub)
                        on_subtask(sub, self._take_frames())
                        current, subtask_start = current + 1, float(status.elapsed_s)
                        self._start_capture(status, subtask_start)
                if current < len(chain.tasks) and time.monotonic() - started > self.limits.wall_s_per_subtask * len(
                        chain.tasks):
                    raise OperatorError(f"chain seed {chain.seed}: not done after "
                                        f"{self.limits.wall_s_per_subtask * len(chain.tasks):.0f} s of wall time "
                                        "(is the graph stuck?)")
        finally:
            self._counting = False
            self._capture_from_ns = None
            if self._trace is not None:
                self._trace.end()
        # A latched e-stop froze the arm for the rest of this chain; the next one starts from a reset scene, so the
        # harness releases it (a robot's operator would) and says which subtask it ended.
        estop = self.release_estop()
        if estop and result.subtasks:
            result.subtasks[-1].estop = estop
            self.node.get_logger().warn(f"chain seed {chain.seed}: the executor's e-stop was latched ({estop}): "
                                        f"subtask {len(result.subtasks)} ended with the arm frozen; released")
        self.spin(0.05)
        self.figures.late_chunk_holds += max(0, self._counter("late_chunk_holds") - late0)
        self.figures.holds += max(0, self._counter("holds") - holds0)
        result.wall_s = round(time.monotonic() - started, 2)
        return result


@dataclass
class GraphRun:
    chains: list[ChainResult]  # finished, in order
    figures: RunFigures
    error: str | None  # why the run stopped early (None: every chain ran)
    log_dir: Path
    nodes_seen: list[str]  # node names the operator saw on the graph
    domain_id: int | None = None  # the ROS domain it ran on (None: ROS_DOMAIN_ID's)


def run_chains_on_graph(graph, chains: Sequence[PlannedEpisode], run_dir: Path, limits: EvalLimits | None = None,
                        policy: bool = True, capture: bool = False,
                        on_chain: Callable[[ChainResult], None] = lambda _: None,
                        on_subtask: Callable[[PlannedEpisode, SubtaskResult, list], None] = lambda *_: None,
                        echo=None, domain_id: int | None = None,
                        on_supervisor: Callable[[Supervisor], None] = lambda _: None,
                        trace_dir: Path | None = None) -> GraphRun:
    """Start `graph` (supervised processes), run `chains` through it from an operator thread, stop it.
    `domain_id`: the ROS domain of this graph and its operator (None: ROS_DOMAIN_ID). Called from the main
    thread, SIGINT/SIGTERM stop the run; from another, the caller stops it through the supervisor it is
    handed (`on_supervisor`). `trace_dir`: a digest of every observation and chunk of each chain (eval_trace)."""
    from ssm_vla_policy.launcher import supervisor_for

    supervisor = supervisor_for(graph, run_dir, echo=echo, domain_id=domain_id)
    on_supervisor(supervisor)
    stop = threading.Event()
    done: list[ChainResult] = []
    state: dict = {"figures": RunFigures(), "nodes": []}

    def operate() -> None:
        evaluator = Evaluator(limits, stop=stop, policy=policy, capture=capture, domain_id=domain_id,
                              trace_dir=trace_dir)
        try:
            evaluator.wait_until_ready()
            state["nodes"] = sorted(n for n, _ in evaluator.node.get_node_names_and_namespaces())
            for chain in chains:
                result = evaluator.run(chain, lambda sub, frames, chain=chain: on_subtask(chain, sub, frames))
                done.append(result)
                on_chain(result)
        except OperatorError as exc:  # a wait cut short by a stop request fails too: say why it was cut
            state["error"] = "interrupted" if stop.is_set() else str(exc)
        except KeyboardInterrupt:
            state["error"] = "interrupted"
        finally:
            state["figures"] = evaluator.figures
            evaluator.close()
            supervisor.request_stop()

    worker = threading.Thread(target=operate, name="eval", daemon=True)
    supervisor.start()  # LookupError: an executable is not installed
    worker.start()
    run = supervisor.run()
    stop.set()
    worker.join(30)
    if not run.ok and "error" not in state:
        state["error"] = run.exits[0].describe().splitlines()[0]
    return GraphRun(done, state["figures"], state.get("error"), supervisor.log_dir, state["nodes"], domain_id)


def run_chains_in_parallel(graph, chains: Sequence[PlannedEpisode], run_dir: Path, workers: int,
                           **kwargs) -> list[GraphRun]:
    """`workers` graphs side by side, each on a ROS domain of its own, chain i on graph i % workers. Lock-step
    makes a chain's outcome independent of which graph ran it (and how fast). A single graph gets a domain of its
    own too: a second evaluation (or collection) started beside it on the same domain would exchange clocks, joint
    states and chunks with it, and both would score nonsense."""
    from ssm_vla_policy.domains import claim_domain_id

    own = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    if workers <= 1:
        return [run_chains_on_graph(graph, chains, run_dir, domain_id=claim_domain_id(avoid=(own,)), **kwargs)]
    domains: list[int] = []
    for _ in range(workers):
        domains.append(claim_domain_id(avoid=(own, *domains)))
    runs: list[GraphRun | None] = [None] * workers
    lock = threading.Lock()
    callback = kwargs.pop("on_chain", lambda _: None)
    supervisors: list[Supervisor] = []
    interrupted = threading.Event()

    def supervised(supervisor: Supervisor) -> None:
        supervisors.append(supervisor)
        if interrupted.is_set():  # the signal came before this graph started
            supervisor.request_stop()

    def interrupt(*_) -> None:  # the workers' supervisors run in threads: the main thread passes signals on
        interrupted.set()
        for supervisor in supervisors:
            supervisor.request_stop()

    def on_chain(result) -> None:
        with lock:  # the caller's bookkeeping (progress bar, results file) sees one chain at a time
            callback(result)

    def work(i: int) -> None:
        runs[i] = run_chains_on_graph(graph, list(chains[i::workers]), run_dir / f"worker{i}", on_chain=on_chain,
                                      domain_id=domains[i], on_supervisor=supervised, **kwargs)

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        threads = [threading.Thread(target=work, args=(i,), name=f"eval-worker{i}") for i in range(workers)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return [r for r in runs if r is not None]
