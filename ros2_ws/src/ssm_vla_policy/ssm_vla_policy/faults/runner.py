"""Runs one fault scenario on the whole sim graph and judges it.

Per scenario: the sim graph in real time (bridge, camera ingest, executor, and the bridge's expert or
policy_node), the cameras a fault needs relayed through the FaultInjector (joint-state faults are the
bridge's own, set through its parameters). An episode
starts; once it has run `inject_after_s` of sim time the fault is injected, and cleared `duration_s`
of wall time later; the run ends when the task is done or its time limit passes. Then the checks:
the command stream within the limits (every scenario), no unexpected death, and the scenario's own
`Expect`.

Why real time and not lock-step: lock-step makes the sim wait for the graph, so a stopped stream
stops the sim's clock with it and every watchdog with it; the faults a robot meets are faults in
time. The promises are bounds (a hold within so many seconds, a task still done), not exact figures,
so they hold on a slow machine too; the measured figures say how far inside the bounds a run was.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ssm_vla_policy.execution.safety import STATE_TIMEOUT
from ssm_vla_policy.faults.command_monitor import COMMAND_STREAM_FILE, CommandMonitor
from ssm_vla_policy.faults.scenarios import STATE_FAULTS, Scenario
from ssm_vla_policy.graph import Graph, GraphOptions, build_graph

TIME_LIMIT_SIM_S = 20.0  # the expert needs at most 6.1 s of sim time for one task alone
WALL_LIMIT_S = 150.0  # per scenario, start-up included
RESET_SETTLE_S = 0.3
FROZEN_AFTER_FRAMES = 5  # 0.5 s of identical frames at 10 Hz
DIAGNOSTICS_WAIT_S = 1.5
MOVING_WAIT_S = 2.0  # sim s a fault waits past its time for the arm to move
SEED = 300_000  # a tuning seed on variant A's layout family; the faults do not depend on it
EXECUTOR_CHUNKS = "executor: chunks"
EXECUTOR_MOTION = "executor: motion"
EXECUTOR_SAFETY = "executor: safety"
NO_REFUSAL = "no chunk rejected"  # the executor's chunks diagnostic before its first refusal
RECORDER_BAG = "recorder: bag"
ERROR_LEVEL = 2  # diagnostic_msgs/DiagnosticStatus.ERROR


@dataclass
class ScenarioResult:
    name: str
    passed: bool
    promise: str
    observed: str
    checks: dict[str, bool] = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    # for the report's plot: wall times (s, from the first command), the commands, the fault's window
    trace: dict = field(default_factory=dict, repr=False)
    # why a check could not be judged on this run (then the scenario has not passed either)
    inconclusive: str = ""

    @property
    def verdict(self) -> str:
        if self.passed:
            return "PASS"
        return "INCONCLUSIVE" if self.inconclusive and all(self.checks.values()) else "FAIL"

    def as_json(self) -> dict:
        return {"pass": self.passed, "verdict": self.verdict, "promise": self.promise, "observed": self.observed,
                "inconclusive": self.inconclusive, "checks": self.checks, "figures": self.figures}


def fault_graph(scenario: Scenario, checkpoint: str = "", camera_size: int = 0, bag_dir: Path | None = None) -> Graph:
    """The sim graph for `scenario`: real time, the bridge's streams through the injector, the targeted node
    not required (its death is the fault, not the end of the run), the recorder where the episode is recorded."""
    # a frozen camera is caught by its repeated frames, a check the sim's noiseless renders need off otherwise
    ingest = {"frozen_after_frames": FROZEN_AFTER_FRAMES} if scenario.fault == "freeze_camera" else {}
    return sim_fault_graph(scenario.relayed, (scenario.target,), scenario.policy == "model", checkpoint, camera_size,
                           ingest, bag_dir if scenario.records else None)


def sim_fault_graph(relayed: tuple[str, ...], optional: tuple[str, ...] = (), model: bool = False,
                    checkpoint: str = "", camera_size: int = 0, ingest: dict | None = None,
                    bag_dir: Path | None = None) -> Graph:
    """The real-time sim graph with the `relayed` streams through the injector, the `optional` nodes not
    required, `ingest`: more camera_ingest parameters, and with a `bag_dir` the recorder writing there."""
    from ssm_vla_policy.faults.injection import proxy_remappings

    options = GraphOptions(profile="sim", timing_mode="realtime", scene_variant="A", expert_policy=not model,
                           checkpoint=checkpoint if model else "", camera_size=camera_size,
                           instruction_from_episode=model, record=bag_dir is not None,
                           bag_dir=str(bag_dir or "bags"), robot_model=False)
    graph = build_graph(options)
    nodes = []
    for spec in graph.nodes:
        if spec.package == "piper_sim_bridge":
            spec = dataclasses.replace(spec, remappings=spec.remappings + proxy_remappings(relayed))
        if spec.name in optional:
            spec = dataclasses.replace(spec, required=False)
        if spec.name == "camera_ingest" and ingest:
            spec = dataclasses.replace(spec, parameters={**spec.parameters, **ingest})
        nodes.append(spec)
    return dataclasses.replace(graph, nodes=tuple(nodes))


@dataclass
class FaultRun:
    """What the operator thread saw, for the judge."""

    episode_started_at: float = float("-inf")  # wall (monotonic) s the runner's own reset returned
    injected_at: float | None = None  # wall (monotonic) s
    cleared_at: float | None = None
    moving_at_injection: bool = False
    ended_at: float | None = None
    success: bool = False
    sim_s: float = 0.0
    error: str = ""
    rejected_before: int = 0
    rejected_after: int = 0
    stale_before: int = 0  # the executor's state-watchdog trips, before the episode and after it
    stale_after: int = 0
    last_rejection: str = ""
    # the executor's newest refusal, each distinct one seen from the fault on (its diagnostics, once a second)
    rejections: list[str] = field(default_factory=list)
    motion_states: list[tuple[float, str]] = field(default_factory=list)  # (wall s, executor motion message)
    reset_at: float | None = None  # sim_reset: when the arm jumped
    executor_restarted: bool = False
    alive_at_end: dict[str, bool] = field(default_factory=dict)  # per node, when the episode ended
    injected: dict[str, int] = field(default_factory=dict)  # what the injector did
    node_exits: list[str] = field(default_factory=list)
    injected_clock_s: float | None = None  # the graph's ROS clock (the sim's /clock) at the fault, as bags stamp
    bag: str = ""  # the episode's bag, where it is recorded
    recorder_diagnostic: tuple[int, str] | None = None  # (level, message) of "recorder: bag" at the end
    stop_answer: tuple[bool, str] | None = None  # stop_recording's (success, message); None: not asked


def run_scenario(scenario: Scenario, run_dir: Path, checkpoint: str = "", camera_size: int = 0,
                 domain_id: int | None = None, echo=None) -> ScenarioResult:
    from ssm_vla_policy.faults.injection import FaultInjector
    from ssm_vla_policy.launcher import process_specs
    from ssm_vla_policy.supervisor import Supervisor
    from ssm_vla_policy.transport import use_large_message_profile

    use_large_message_profile()  # the injector relays camera frames: the same transport as the graph's
    graph = fault_graph(scenario, checkpoint, camera_size, run_dir / "bags")
    environ = dict(os.environ, **({"ROS_DOMAIN_ID": str(domain_id)} if domain_id is not None else {}))
    supervisor = Supervisor(process_specs(graph, run_dir, environ), log_dir=run_dir / "logs", echo=echo)
    monitor = CommandMonitor.for_piper()
    run = FaultRun()
    stop = threading.Event()

    def operate() -> None:
        from ssm_vla_policy.evaluation import EvalLimits, Evaluator
        from ssm_vla_policy.graph_operator import OperatorError

        injector = FaultInjector(monitor, scenario.relayed, domain_id)
        evaluator = Evaluator(EvalLimits(), stop=stop, policy=scenario.policy == "model", domain_id=domain_id)
        try:
            evaluator.wait_until_ready()
            _drive(scenario, evaluator, injector, supervisor, run, stop)
        except OperatorError as exc:
            run.error = "interrupted" if stop.is_set() else str(exc)
        except Exception as exc:  # noqa: BLE001 (the judge reports it; the graph must still be stopped)
            run.error = f"{type(exc).__name__}: {exc}"
        finally:
            injector.clear()
            injector.close()
            evaluator.close()
            supervisor.request_stop()

    worker = threading.Thread(target=operate, name=f"fault-{scenario.name}", daemon=True)
    supervisor.start()
    worker.start()
    result = supervisor.run(duration_s=WALL_LIMIT_S)
    stop.set()
    worker.join(30)
    run.node_exits = [e.describe().splitlines()[0] for e in result.exits]
    if result.reason == "duration" and not run.error:
        run.error = f"not done after {WALL_LIMIT_S:.0f} s of wall time"
    monitor.save(run_dir / COMMAND_STREAM_FILE)
    return judge(scenario, run, monitor)


def _executor_counter(evaluator, key: str) -> int:
    return int(evaluator.diagnostic_value(EXECUTOR_CHUNKS, key, "0") or 0)


def _state_timeouts(evaluator) -> int:
    return int(evaluator.diagnostic_value(EXECUTOR_SAFETY, f"rule_{STATE_TIMEOUT}", "0") or 0)


def _note_refusal(evaluator, run: FaultRun) -> None:
    """The executor's latest refusal, once, if it came from the fault on (its diagnostics hold only the newest)."""
    refusal = evaluator.diagnostics.get(EXECUTOR_CHUNKS)
    if run.injected_at is not None and refusal is not None and refusal.message not in run.rejections \
            and refusal.message != NO_REFUSAL:
        run.rejections.append(refusal.message)


def _drive(scenario: Scenario, evaluator, injector, supervisor, run: FaultRun, stop: threading.Event) -> None:
    """Start the episode, inject and clear the fault on time, follow the episode to its end."""
    deadline = time.monotonic() + WALL_LIMIT_S
    while not _has_commands(injector) and time.monotonic() < deadline:  # the executor is up and sending
        evaluator.spin(0.05)
    recording = _Recording(evaluator, scenario) if scenario.records else None
    if recording is not None:
        run.bag = recording.start()
    first = evaluator.reset([scenario.task], SEED, "A")
    run.episode_started_at = time.monotonic()
    episode = first.episode_id
    evaluator.spin(0.2)
    run.rejected_before = _executor_counter(evaluator, "rejected")
    run.stale_before = _state_timeouts(evaluator)
    pids = supervisor.pids()
    while not stop.is_set() and time.monotonic() < deadline:
        evaluator.spin(0.02)
        now = time.monotonic()
        motion = evaluator.diagnostics.get(EXECUTOR_MOTION)
        if motion is not None and (not run.motion_states or run.motion_states[-1][1] != motion.message):
            run.motion_states.append((now, motion.message))
        _note_refusal(evaluator, run)
        status = evaluator.status
        if status is None or status.episode_id != episode:
            continue
        run.sim_s = float(status.elapsed_s)
        due = status.elapsed_s >= scenario.inject_after_s
        # while the arm moves (a hold of a still arm proves nothing); a still one gets it MOVING_WAIT_S later
        if run.injected_at is None and due and (injector.monitor.moving_at(now)
                                                or status.elapsed_s >= scenario.inject_after_s + MOVING_WAIT_S):
            run.injected_at = now
            run.injected_clock_s = status.header.stamp.sec + status.header.stamp.nanosec * 1e-9
            run.moving_at_injection = injector.monitor.moving_at(now)
            episode = inject_fault(scenario, evaluator, injector, supervisor, pids, run) or episode
        if run.injected_at is not None and run.cleared_at is None and now >= run.injected_at + scenario.duration_s:
            clear_fault(scenario, injector, pids)
            run.cleared_at = time.monotonic()
        if status.success or status.elapsed_s >= TIME_LIMIT_SIM_S:
            if run.cleared_at is None:  # the task ended during the fault: clear it before judging
                clear_fault(scenario, injector, pids)
                run.cleared_at = time.monotonic()
            run.success = bool(status.success)
            break
    run.ended_at = time.monotonic()
    while time.monotonic() < run.ended_at + DIAGNOSTICS_WAIT_S:  # diagnostics come once a second: the newest counters
        evaluator.spin(0.05)
        _note_refusal(evaluator, run)  # a short fault can end with the episode before the next diagnostics message
    run.rejected_after = _executor_counter(evaluator, "rejected")
    run.stale_after = _state_timeouts(evaluator)
    run.alive_at_end = supervisor.alive()
    run.injected = {"messages_relayed": injector.relayed, "messages_dropped": injector.dropped, "messages_corrupted": injector.corrupted,
                    "bad_chunks_sent": injector.chunks_sent}
    status = evaluator.diagnostics.get(EXECUTOR_CHUNKS)
    run.last_rejection = status.message if status is not None else ""
    if recording is not None:
        recorder = evaluator.diagnostics.get(RECORDER_BAG)
        run.recorder_diagnostic = None if recorder is None else (int.from_bytes(recorder.level, "little"),
                                                                 recorder.message)
        if run.alive_at_end.get("recorder", False):
            run.stop_answer = recording.stop(run.success)


class _Recording:
    """The episode's recording, started and stopped as `ssm-vla collect` does."""

    def __init__(self, evaluator, scenario: Scenario) -> None:
        from ssm_vla.interface import STACK
        from ssm_vla_msgs.srv import StartRecording, StopRecording

        self.evaluator, self.scenario = evaluator, scenario
        self._start = evaluator.node.create_client(StartRecording, STACK.start_recording_service)
        self._stop = evaluator.node.create_client(StopRecording, STACK.stop_recording_service)
        self._types = StartRecording, StopRecording

    def start(self) -> str:
        from ssm_vla_policy.graph_operator import OperatorError

        request = self._types[0].Request(tasks=[self.scenario.task], instructions=[""], seed=SEED, variant="A",
                                         source="scripted_expert", extra_json='{"fault": "%s"}' % self.scenario.name)
        answer = self.evaluator.call(self._start, request, "start recording")
        if not answer.success:
            raise OperatorError(f"the recorder refused to start: {answer.message}")
        return answer.bag_path

    def stop(self, success: bool) -> tuple[bool, str]:
        request = self._types[1].Request(outcome=self._types[1].Request.OUTCOME_SUCCESS if success else
                                         self._types[1].Request.OUTCOME_FAILURE)
        answer = self.evaluator.call(self._stop, request, "stop recording")
        return bool(answer.success), answer.message


def _has_commands(injector) -> bool:
    return len(injector.monitor.times) > 0


def inject_fault(scenario: Scenario, evaluator, injector, supervisor, pids: dict[str, int], run: FaultRun) -> int | None:
    """Start the fault; a new episode id if the fault started one."""
    kind = scenario.fault
    if kind == "sim_reset":
        status = evaluator.reset([scenario.task], SEED, "A")  # the arm jumps back to its start pose
        run.reset_at = time.monotonic()
        return status.episode_id
    if kind == "kill_policy":
        os.kill(pids[scenario.target], signal.SIGKILL)
    elif kind == "stop_policy":
        os.kill(pids[scenario.target], signal.SIGSTOP)
    elif kind == "restart_executor":
        supervisor.restart(scenario.target)
        run.executor_restarted = True
    elif kind == "kill_recorder":
        os.kill(pids[scenario.target], signal.SIGKILL)
    elif kind == "recorder_disk_full":
        # The limit is per file: the bag's file may grow `room_bytes` more, then every write fails as on a full disk.
        mcap = Path(run.bag) / f"{Path(run.bag).name}.mcap"
        _, hard = resource.prlimit(pids[scenario.target], resource.RLIMIT_FSIZE)
        room = int(scenario.params.get("room_bytes", 65536))
        resource.prlimit(pids[scenario.target], resource.RLIMIT_FSIZE, (mcap.stat().st_size + room, hard))
    elif kind in STATE_FAULTS:  # the bridge's own: a relayed state would come a process hop late
        injector.set_driver_fault(kind, scenario.target)
        run.injected_at = time.monotonic()  # from when the bridge has it
    else:
        injector.start(kind, scenario.target, scenario.params)
    return None


def clear_fault(scenario: Scenario, injector, pids: dict[str, int]) -> None:
    if scenario.fault == "stop_policy":
        os.kill(pids[scenario.target], signal.SIGCONT)
    if scenario.fault in STATE_FAULTS:
        injector.set_driver_fault("")
    injector.clear()


def _moved_back(monitor: CommandMonitor, reset_at: float, old_pose: np.ndarray, window_s: float = 0.25) -> float | None:
    """How far (rad, the largest joint) the measured arm came back toward `old_pose` within `window_s` of the reset:
    0 when it held where the reset put it (or went elsewhere)."""
    after = [m[:6] for t, m in zip(monitor.measured_times, monitor.measured) if reset_at <= t <= reset_at + window_s]
    if not after:
        return None
    distance = [float(np.max(np.abs(m - old_pose[:6]))) for m in after]
    return round(max(0.0, distance[0] - min(distance)), 4)


# -- the judge -------------------------------------------------------------------------------------------
def judge_bag(run: FaultRun, within_s: float, checks: dict, notes: list, figures: dict) -> None:
    """The bag reads back (complete, or recovered by a scan) up to `within_s` before the fault."""
    from ssm_vla.data.bags import BagError, open_episode

    try:
        episode = open_episode(run.bag)
    except BagError as exc:
        checks["bag_readable"] = False
        notes.append(f"the bag does not read back: {exc}")
        return
    recovery = episode.recovery
    last_ns = recovery.last_stamp_ns if recovery is not None else max(
        (stamp for _, stamp, _ in episode.messages()), default=None)
    lag = None if last_ns is None or run.injected_clock_s is None else run.injected_clock_s - last_ns / 1e9
    figures["bag"] = {"path": run.bag, "state": episode.state, "messages": sum(t.count for t in episode.topics.values()),
                      "readable_to_s_before_fault": None if lag is None else round(lag, 3),
                      "reason": recovery.reason if recovery is not None else ""}
    checks["bag_readable"] = lag is not None and lag <= within_s
    notes.append(f"the bag ({episode.state}) reads back to {lag:+.2f} s before the fault (bound {within_s:.1f} s), "
                 f"{figures['bag']['messages']} messages" if lag is not None else "the bag holds no message")


def judge(scenario: Scenario, run: FaultRun, monitor: CommandMonitor) -> ScenarioResult:
    expect = scenario.expect
    checks: dict[str, bool] = {}
    notes: list[str] = []
    figures: dict = {"commands": len(monitor.times), "sim_s": round(run.sim_s, 3)}
    if run.error:
        checks["ran"] = False
        notes.append(f"run failed: {run.error}")
    if run.injected_at is None:
        checks["injected"] = False
        notes.append("the fault was never injected (the episode ended first)")
        return ScenarioResult(scenario.name, False, scenario.promise, "; ".join(notes), checks, figures)
    t0, t1 = run.injected_at, run.cleared_at or run.ended_at
    # The runner's own reset teleports the arm to the episode's start: the executor's hold there is not part of the
    # scenario (sim_reset_mid_motion judges a reset mid-motion), so judging starts RESET_SETTLE_S after it.
    analysis = monitor.analyse(skip=[(float("-inf"), run.episode_started_at + RESET_SETTLE_S)])
    figures["peak_fraction_of_limit"] = {k: round(v, 3) for k, v in analysis.peak_ratio.items()}
    figures["holds_at_measured_arm"] = analysis.holds_at_measured
    figures["commands_lost_by_the_monitor"] = analysis.commands_lost
    figures["commands_unseen_at_start"] = analysis.commands_unseen_at_start
    checks["within_limits"] = not analysis.violations
    notes.append("limits kept" if not analysis.violations else
                 f"{len(analysis.violations)} limit violation(s), first: {analysis.violations[0]} "
                 f"{analysis.violations[0].time_s - t0:+.2f} s from the fault")
    unexpected = [e for e in run.node_exits if f"'{scenario.target}'" not in e or not scenario.target]
    checks["no_unexpected_exit"] = not unexpected
    if unexpected:
        notes.append("; ".join(unexpected))
    if expect.hold_within_s is not None:
        held = monitor.held_from(t0, t1)
        latency = None if held is None else held - t0
        # A silent executor holds at once; one that stops a moving arm takes as long as its jerk-limited stop
        # from the speed it had, which the bound adds (measured from the stream up to the base bound).
        stopping = 0.0 if expect.silent else monitor.stopping_time_s(t0 - 0.05, t0 + expect.hold_within_s)
        bound = expect.hold_within_s + stopping
        figures["hold_latency_s"] = None if latency is None else round(latency, 3)
        figures["hold_bound_s"] = round(bound, 3)
        figures["moving_at_injection"] = run.moving_at_injection
        checks["moving_when_injected"] = run.moving_at_injection
        checks["held_in_time"] = latency is not None and latency <= bound
        stop_text = f" + {stopping:.2f} s to stop" if stopping else ""
        notes.append(f"held {latency:.2f} s after the fault (bound {expect.hold_within_s:.2f} s{stop_text})"
                     if latency is not None else f"never held during the {t1 - t0:.1f} s fault")
        if not run.moving_at_injection:
            notes.append("the arm was still when the fault came (inconclusive)")
    gap = monitor.state_gap(t0, t1) if expect.silent else None
    if gap is not None:
        # On the graph's clock, between the last good state before the fault and the first after it: the
        # executor's own reaction (its last command's stamp after that state), and silence after it. Delivery to
        # this process, a hop that a busy machine stretches, is part of neither.
        last_good, first_good = gap
        stamps = monitor.commands_stamped(last_good, first_good)
        reaction = max(stamps, default=last_good) - last_good
        sent = sum(1 for stamp in stamps if stamp > last_good + expect.hold_within_s)
        figures["states_missing_s"] = round(first_good - last_good, 3)
        figures["silent_after_last_state_s"] = round(reaction, 3)
        figures["commands_during_fault"] = sent
        checks["held_in_time"] = reaction <= expect.hold_within_s
        checks["silent_during_fault"] = sent == 0
        notes.append(f"last command {reaction:.3f} s after the last good state, on the graph's clock "
                     f"(bound {expect.hold_within_s:.2f} s)")
        notes.append("no command during the fault" if sent == 0 else f"{sent} command(s) during the fault")
    elif expect.silent:
        sent = monitor.commands_between(t0 + 0.15, t1)
        figures["commands_during_fault"] = sent
        checks["silent_during_fault"] = sent == 0
        notes.append("no command during the fault" if sent == 0 else f"{sent} command(s) during the fault")
    if expect.rejected_chunks:
        rejected = run.rejected_after - run.rejected_before
        figures["chunks_rejected"] = rejected
        checks["chunks_rejected"] = rejected >= expect.rejected_chunks
        figures["refusals_seen"] = run.rejections[:10]
        seen = "; ".join(run.rejections[:3]) or run.last_rejection
        notes.append(f"{rejected} chunk(s) refused (seen from the fault on: {seen})")
    if expect.moves_again_within_s is not None and run.cleared_at is not None:
        again = monitor.moved_between(run.cleared_at, run.cleared_at + expect.moves_again_within_s)
        checks["moves_again"] = again
        notes.append("moved again after the fault" if again else
                     f"did not move within {expect.moves_again_within_s:.1f} s after the fault")
    if scenario.fault == "sim_reset" and run.reset_at is not None:
        first_after = [q for t, q in zip(monitor.times, monitor.commands) if t > run.reset_at + 0.1][:1]
        before = [q for t, q in zip(monitor.times, monitor.commands) if t < run.reset_at][-1:]
        if first_after and before:
            # Driven back would mean: commands near the pre-reset pose after the reset.
            back = float(np.max(np.abs(first_after[0][:6] - before[0][:6])))
            figures["command_change_across_reset_rad"] = round(back, 3)
            figures["arm_moved_back_rad"] = _moved_back(monitor, run.reset_at, before[0])
    if expect.bag_readable_to_s is not None:
        judge_bag(run, expect.bag_readable_to_s, checks, notes, figures)
    if expect.recording_failure_reported:
        level, message = run.recorder_diagnostic or (None, "no diagnostics")
        answer_ok, answer = run.stop_answer or (None, "not asked")
        reported = level == ERROR_LEVEL and "recording failed" in message and answer_ok is False \
            and "had failed" in answer
        checks["failure_reported"] = reported and run.alive_at_end.get("recorder", False)
        figures["recorder_diagnostic"] = message
        figures["stop_recording_answer"] = answer
        notes.append(f"the recorder reported: {message!r}; stop_recording answered {answer!r}" if reported else
                     f"failure not reported as promised (diagnostic level {level}: {message!r}; stop: {answer!r}; "
                     f"recorder alive: {run.alive_at_end.get('recorder', False)})")
    if expect.restarted_node:
        checks["restarted"] = run.executor_restarted and run.alive_at_end.get(expect.restarted_node, False)
    figures["task_done"] = run.success
    figures["injected"] = run.injected
    # The machine starving the graph (states later than the executor's 50 ms watchdog) also fails a task, by
    # holds that no fault caused: then whether this fault disturbed the task cannot be told from this run.
    starved = max(0, run.stale_after - run.stale_before) if scenario.fault not in STATE_FAULTS else 0
    figures["state_watchdog_trips"] = max(0, run.stale_after - run.stale_before)
    inconclusive = ""
    if expect.episode_succeeds and not run.success and starved:
        inconclusive = (f"task not done, but the executor's state watchdog tripped {starved} time(s) without a "
                        "joint-state fault: this machine did not keep the driver's 200 Hz")
        notes.append(f"inconclusive: {inconclusive}")
    elif expect.episode_succeeds:
        checks["task_done"] = run.success
    notes.append(f"task done in {run.sim_s:.1f} s of sim time" if run.success else
                 f"task not done ({run.sim_s:.1f} s of sim time)")
    figures["executor_states"] = list(dict.fromkeys(m for t, m in run.motion_states if t >= t0))[:6]
    passed = all(checks.values()) and not inconclusive
    origin = monitor.times[0] if monitor.times else t0
    trace = {"times": [t - origin for t in monitor.times], "commands": monitor.commands,
             "fault": (t0 - origin, t1 - origin), "violations": [v.time_s - origin for v in analysis.violations]}
    return ScenarioResult(scenario.name, passed, scenario.promise, "; ".join(notes), checks, figures, trace,
                          inconclusive)
