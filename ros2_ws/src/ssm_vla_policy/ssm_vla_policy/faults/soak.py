"""The soak run: one graph for MINUTES, episodes back to back, a random fault in each, limits checked
throughout, and every node's memory and CPU sampled once a second.

Faults are drawn (seeded) from the scenarios that one long-running graph can take: camera and joint-state
faults through the injector, bad and flooded chunks, sim resets mid-motion, and an executor restart now and
then. Process faults of the policy need policy_node, and the recorder's faults a recorded episode; both stay
with the scenario runs.
"""

from __future__ import annotations

import json
import os
import random
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np

from ssm_vla_policy.faults.command_monitor import COMMAND_STREAM_FILE, CommandMonitor
from ssm_vla_policy.faults.scenarios import SCENARIOS, Scenario
from ssm_vla_policy.process_stats import process_sample

SOAK_TASKS = ("lift_blue_block", "push_red_block_left", "push_red_block_right", "put_ball_in_box", "stack_blocks",
              "open_drawer", "close_drawer")
EPISODE_SIM_S = 20.0
RELAYED = ("scene", "wrist")


def soak_scenarios() -> list[Scenario]:
    return [s for s in SCENARIOS if s.policy == "expert" and not s.records]


@dataclass
class ResourceLog:
    """Per node: (wall s since start, RSS MB, CPU s) once a second."""

    samples: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    _keys: dict[int, str] = field(default_factory=dict)  # pid -> its series: a restarted node gets a new one

    def sample(self, pids: dict[str, int], t: float) -> None:
        for name, pid in pids.items():
            if pid not in self._keys:
                earlier = sum(1 for key in self._keys.values() if key.split(" ")[0] == name)
                self._keys[pid] = name if not earlier else f"{name} (restart {earlier})"
            value = process_sample(pid)
            if value is not None:
                self.samples.setdefault(self._keys[pid], []).append((t, *value))

    def summary(self) -> dict:
        out = {}
        for name, rows in self.samples.items():
            a = np.array(rows)
            if len(a) < 3:
                continue
            half = a[len(a) // 2:]  # growth after warm-up: the second half's slope
            span = a[-1, 0] - a[0, 0]
            # a process that lived less than a minute (a restarted node's first life) is still starting up
            slope = float(np.polyfit(half[:, 0], half[:, 1], 1)[0]) * 3600 if span >= 60 else None
            cpu = [(b[2] - c[2]) / (b[0] - c[0]) for c, b in pairwise(a) if b[0] > c[0] and b[2] >= c[2]]
            out[name] = {"rss_start_mb": round(float(a[0, 1]), 1), "rss_end_mb": round(float(a[-1, 1]), 1),
                         "rss_peak_mb": round(float(a[:, 1].max()), 1),
                         "rss_growth_mb_per_hour_second_half": None if slope is None else round(slope, 1),
                         "cpu_mean_cores": round(float(np.mean(cpu)), 3) if cpu else None,
                         "sampled_s": round(float(span), 1)}
        return out

    def plot(self, path: Path) -> Path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (mem, cpu) = plt.subplots(2, 1, figsize=(8, 5), dpi=100, sharex=True)
        for name, rows in self.samples.items():
            a = np.array(rows)
            mem.plot(a[:, 0] / 60, a[:, 1], label=name, lw=1)
            if len(a) > 1:
                dt = np.diff(a[:, 0])
                cpu.plot(a[1:, 0] / 60, np.clip(np.diff(a[:, 2]) / np.where(dt > 0, dt, 1), 0, None), lw=0.6,
                         label=name)
        mem.set_ylabel("RSS (MB)")
        cpu.set_ylabel("CPU (cores)")
        cpu.set_xlabel("minutes")
        mem.legend(fontsize=7, ncol=3)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        return path


def run_soak(minutes: float, run_dir: Path, seed: int = 0, domain_id: int | None = None, echo=None,
             progress=lambda text: None) -> dict:
    from ssm_vla_policy.faults.injection import FaultInjector
    from ssm_vla_policy.faults.runner import RESET_SETTLE_S, SEED, FaultRun, clear_fault, inject_fault, sim_fault_graph
    from ssm_vla_policy.launcher import process_specs
    from ssm_vla_policy.supervisor import Supervisor
    from ssm_vla_policy.transport import use_large_message_profile

    use_large_message_profile()
    graph = sim_fault_graph(RELAYED, ("executor",))
    environ = dict(os.environ, **({"ROS_DOMAIN_ID": str(domain_id)} if domain_id is not None else {}))
    supervisor = Supervisor(process_specs(graph, run_dir, environ), log_dir=run_dir / "logs", echo=echo)
    monitor = CommandMonitor.for_piper()
    resources = ResourceLog()
    rng = random.Random(seed)
    pool = soak_scenarios()
    state: dict = {"episodes": 0, "done": 0, "faults": Counter(), "error": "", "holds": 0, "rejected": 0}
    stop = threading.Event()
    started = time.monotonic()
    resets: list[float] = []  # wall times the soak's own episode resets returned
    episodes: list[dict] = []  # per episode: its task, fault and (wall) times, to say where a violation happened

    def sample() -> None:
        while not stop.wait(1.0):
            resources.sample({**supervisor.pids(), "faults_runner": os.getpid()}, time.monotonic() - started)

    def operate() -> None:
        from ssm_vla_policy.evaluation import EvalLimits, Evaluator
        from ssm_vla_policy.graph_operator import OperatorError

        injector = FaultInjector(monitor, RELAYED, domain_id)
        evaluator = Evaluator(EvalLimits(), stop=stop, policy=False, domain_id=domain_id)
        counted = {"holds": 0, "rejected": 0}  # the executor's counters, summed over its restarts

        def note_counters() -> None:
            for key, name, status in (("holds", "holds", "executor: safety"), ("rejected", "rejected",
                                                                                 "executor: chunks")):
                value = int(evaluator.diagnostic_value(status, name, "0") or 0)
                if value < counted[key]:  # a restarted executor counts from 0 again
                    state[key] += counted[key]
                counted[key] = value

        try:
            evaluator.wait_until_ready()
            deadline = started + minutes * 60
            while time.monotonic() < deadline and not stop.is_set():
                scenario = rng.choice(pool)
                task = rng.choice(SOAK_TASKS)
                status = evaluator.reset([task], SEED + state["episodes"], "A")
                resets.append(time.monotonic())
                episode, run = status.episode_id, FaultRun()
                inject_at, length = rng.uniform(0.5, 3.0), rng.uniform(0.5, 1.5)
                episodes.append({"episode": state["episodes"] + 1, "task": task, "fault": scenario.name,
                                 "reset_at": resets[-1], "run": run})
                pids = supervisor.pids()
                state["episodes"] += 1
                while not stop.is_set():
                    evaluator.spin(0.02)
                    note_counters()
                    status = evaluator.status
                    if status is None or status.episode_id != episode:
                        continue
                    now = time.monotonic()
                    if run.injected_at is None and status.elapsed_s >= inject_at:
                        run.injected_at = now
                        target = scenario.target if scenario.fault != "drop_camera" else rng.choice(("scene", "wrist"))
                        chosen = scenario if target == scenario.target else _retarget(scenario, target)
                        episode = inject_fault(chosen, evaluator, injector, supervisor, pids, run) or episode
                        state["faults"][scenario.name] += 1
                    if run.injected_at is not None and run.cleared_at is None and now >= run.injected_at + length:
                        clear_fault(scenario, injector, pids)
                        run.cleared_at = now
                    if status.success or status.elapsed_s >= EPISODE_SIM_S:
                        if run.cleared_at is None:
                            clear_fault(scenario, injector, pids)
                        state["done"] += bool(status.success)
                        break
                progress(f"{(time.monotonic() - started) / 60:5.1f} min: {state['episodes']} episodes, "
                         f"{state['done']} done, last fault {scenario.name}")
            until = time.monotonic() + 1.5  # diagnostics come once a second: the newest counters
            while time.monotonic() < until:
                evaluator.spin(0.05)
            note_counters()
            state["holds"] += counted["holds"]
            state["rejected"] += counted["rejected"]
        except OperatorError as exc:
            state["error"] = "interrupted" if stop.is_set() else str(exc)
        except Exception as exc:  # noqa: BLE001 (reported; the graph must still be stopped)
            state["error"] = f"{type(exc).__name__}: {exc}"
        finally:
            injector.clear()
            injector.close()
            evaluator.close()
            supervisor.request_stop()

    sampler = threading.Thread(target=sample, name="soak-resources", daemon=True)
    worker = threading.Thread(target=operate, name="soak", daemon=True)
    supervisor.start()
    sampler.start()
    worker.start()
    result = supervisor.run(duration_s=minutes * 60 + 300)
    stop.set()
    worker.join(30)
    # each episode's own reset teleports the arm (judged as a fault only where a fault drew it: sim_reset)
    analysis = monitor.analyse(skip=[(t - 0.05, t + RESET_SETTLE_S) for t in resets])
    restarted = state["faults"]["executor_restarted"] > 0
    exits = [e for e in result.exits if not (restarted and e.name == "executor" and e.returncode == -9)]
    report = {
        "ok": not analysis.violations and not state["error"] and not exits,
        "minutes": round((time.monotonic() - started) / 60, 1), "seed": seed,
        "episodes": state["episodes"], "tasks_done": state["done"], "faults_injected": dict(state["faults"]),
        "faults_total": sum(state["faults"].values()), "limit_violations": len(analysis.violations),
        "first_violations": [where(v, episodes) for v in analysis.violations[:20]],
        "peak_fraction_of_limit": {k: round(v, 3) for k, v in analysis.peak_ratio.items()},
        "executor_holds": state["holds"], "chunks_rejected": state["rejected"], "commands": len(monitor.times),
        "commands_lost_by_the_monitor": analysis.commands_lost,
        # sent by a new executor process before the monitor's subscription matched it: its continuity is unjudged
        "commands_unseen_at_start": analysis.commands_unseen_at_start,
        "executor_lives_seen_late": analysis.late_starts,
        "node_exits": [e.describe().splitlines()[0] for e in exits], "error": state["error"],
        "resources": resources.summary(),
    }
    run_dir.mkdir(parents=True, exist_ok=True)
    if analysis.violations:  # the whole stream, to look at what led up to each (tens of MB for 30 minutes)
        monitor.save(run_dir / COMMAND_STREAM_FILE)
        report["command_stream"] = str(run_dir / COMMAND_STREAM_FILE)
    report["plot"] = str(resources.plot(run_dir / "soak_resources.png"))
    (run_dir / "soak.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    return report


def where(violation, episodes: list[dict]) -> str:
    """The violation with the episode, task and fault it happened in, and its time from that fault."""
    before = [e for e in episodes if e["reset_at"] <= violation.time_s]
    if not before:
        return f"{violation} (before the first episode)"
    episode, run = before[-1], before[-1]["run"]
    if run.injected_at is None:
        when = "before its fault"
    else:
        when = f"{violation.time_s - run.injected_at:+.2f} s from the fault" + (
            f", which lasted {run.cleared_at - run.injected_at:.2f} s" if run.cleared_at is not None else "")
    return f"{violation}: episode {episode['episode']} ({episode['task']}, {episode['fault']}), {when}"


def _retarget(scenario: Scenario, target: str) -> Scenario:
    import dataclasses

    return dataclasses.replace(scenario, target=target)
