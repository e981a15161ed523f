"""Closed-loop evaluation results, CALVIN style (ROS-free): chains of subtasks, and what they add up to.

A chain is a sequence of tasks attempted one after the other in the same scene; it ends at the first
subtask that fails (time limit), as in CALVIN. Success after k = the fraction of chains whose first k
subtasks all succeeded; average length = the mean number of subtasks completed in a row.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

# An `ssm-vla eval --out` directory: the run's journal (appended as chains finish, so a rerun goes on from there) and,
# once every chain is done, its summary.
CHAINS_FILE = "chains.jsonl"  # one finished chain per line
RUN_FILE = "eval_run.json"  # what the chains in CHAINS_FILE were run with
SUMMARY_FILE = "eval.json"


@dataclass
class SubtaskResult:
    task: str
    instruction: str
    success: bool
    sim_s: float  # sim time from the subtask's start to its success (or to the time limit)
    stalled: bool = False  # failed because sim time stopped moving (the graph stopped answering), not the time limit
    estop: str = ""  # the executor's e-stop latched during it (its reason): the arm was frozen from then on


@dataclass
class ChainResult:
    seed: int
    tasks: tuple[str, ...]
    subtasks: list[SubtaskResult] = field(default_factory=list)  # attempted ones, in order
    wall_s: float = 0.0
    error: str = ""  # the harness could not run it (not the policy failing)

    @property
    def completed(self) -> int:
        """Subtasks done in a row from the start."""
        n = 0
        for s in self.subtasks:
            if not s.success:
                break
            n += 1
        return n


def chain_from_record(record: dict) -> ChainResult:
    """A chain as chains.jsonl (and eval.json's chain_results) hold it; KeyError, TypeError or ValueError: not one."""
    return ChainResult(int(record["seed"]), tuple(record["tasks"]),
                       [SubtaskResult(**s) for s in record["subtasks"]], float(record.get("wall_s", 0.0)))


def success_after(chains: Sequence[ChainResult], length: int) -> list[float]:
    """Fraction of chains with their first k subtasks done, for k = 1..length."""
    if not chains:
        return [0.0] * length
    done = np.array([c.completed for c in chains])
    return [float(np.mean(done >= k)) for k in range(1, length + 1)]


def average_length(chains: Sequence[ChainResult]) -> float:
    return float(np.mean([c.completed for c in chains])) if chains else 0.0


def per_task(chains: Sequence[ChainResult]) -> dict[str, dict]:
    """{task: {success, episodes, successes, mean_sim_s}} over every attempted subtask."""
    out: dict[str, dict] = {}
    for chain in chains:
        for s in chain.subtasks:
            t = out.setdefault(s.task, {"episodes": 0, "successes": 0, "_sim": []})
            t["episodes"] += 1
            t["successes"] += s.success
            if s.success:
                t["_sim"].append(s.sim_s)
    for t in out.values():
        sims = t.pop("_sim")
        t["success"] = round(t["successes"] / t["episodes"], 4)
        t["mean_sim_s_to_success"] = round(float(np.mean(sims)), 2) if sims else None
    return dict(sorted(out.items()))


def summary(chains: Sequence[ChainResult], chain_length: int) -> dict:
    return {"chains": len(chains), "chain_length": chain_length,
            "stalled_subtasks": sum(s.stalled for c in chains for s in c.subtasks),
            "estopped_subtasks": sum(bool(s.estop) for c in chains for s in c.subtasks),
            "avg_len": round(average_length(chains), 4),
            "success_after": [round(r, 4) for r in success_after(chains, chain_length)],
            "per_task": per_task(chains)}
