"""Evaluation runs side by side (ROS-free): the same episodes scored for several policies, with the uncertainty.

    runs = [load_run("evals/vla-tiny-A-single"), load_run("evals/vla-act-A-single")]
    table = compare(runs)          # refuses runs that did not attempt the same episodes, naming the setting
    print(markdown(table)); write_bars(table, Path("compare.png"))

Runs compare only when they attempted the same chains (seeds and tasks) under the same protocol (variant,
chain length, timing, inference cost, time limit). Each rate comes with its Wilson 95 % interval. Because the runs
share their episodes, each run is also compared with the first (the reference) episode by episode: the exact
McNemar test on the episodes that only one of the two solved. An episode here is a chain's first subtask, which is
the whole episode with --chain-length 1.

A claim ("A > B", optionally on some tasks) is tested on the same pairs: `compare(runs, claims=[Claim.parse(
"full>causal")])` gives each claim's discordant counts, its exact McNemar p and that p after Holm's correction over
all the claims of the call, and a verdict at the 5 % level: holds, reversed, or undecided (with the direction seen).

An unfinished run (its --out directory has the journal, chains.jsonl, but no eval.json yet) compares too, on the
episodes it has done: `compare(runs, common=True)` scores every run on the episodes all of them attempted, each
run's figures recomputed from those episodes alone.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ssm_vla_policy.eval_results import CHAINS_FILE, RUN_FILE, SUMMARY_FILE, ChainResult, chain_from_record, summary
from ssm_vla_policy.resumable import read_jsonl

# Settings of `ssm-vla eval` that change what an episode is; runs that differ in one do not compare.
PROTOCOL = ("variant", "chain_length", "timing", "policy_latency_s", "time_limit_s")
Z_95 = 1.959964  # two-sided 95 % normal quantile
# The policy node and executor under the run (eval.json); a run read from its journal has none of them.
NODE_FIGURES = ("latency_p50_ms", "latency_p99_ms", "late_chunk_holds", "executor_holds")
ALPHA = 0.05  # a claim holds (or is reversed) when its Holm-corrected p is below this


class ComparisonError(ValueError):
    """Runs that cannot be compared, or a run directory that is not an evaluation (names the file or setting)."""


Episode = tuple[int, str]  # (chain seed, first task)


@dataclass(frozen=True)
class EvalRun:
    name: str
    path: Path
    summary: dict  # eval.json, or for an unfinished run the same figures computed from its journal
    chains: dict[Episode, ChainResult]  # the chains with at least one attempted subtask
    finished: bool = True  # False: fewer chains than planned (interrupted, or read from a running run's journal)

    @property
    def first_subtask(self) -> dict[Episode, bool]:
        """Each episode: did its chain's first subtask succeed."""
        return {key: chain.subtasks[0].success for key, chain in self.chains.items()}


def load_run(path: str | Path, name: str | None = None) -> EvalRun:
    """An `ssm-vla eval --out` directory (or its eval.json); a directory with only the journal of an unfinished run
    (chains.jsonl and eval_run.json) gives that run as far as it got."""
    path = Path(path)
    if path.is_dir() and not (path / SUMMARY_FILE).exists() and (path / CHAINS_FILE).exists():
        return _unfinished_run(path, name or path.name)
    file = path / SUMMARY_FILE if path.is_dir() else path
    try:
        summary = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ComparisonError(f"{file}: no such file (give the --out directory of an `ssm-vla eval`)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ComparisonError(f"{file}: not a readable evaluation summary ({exc})") from None
    missing = [k for k in (*PROTOCOL, "chain_results", "per_task", "avg_len") if k not in summary]
    if missing:
        raise ComparisonError(f"{file}: not an `ssm-vla eval` summary (no {', '.join(missing)})")
    chains = _chains(summary["chain_results"], file)
    finished = len(chains) >= int(summary.get("planned", len(chains)))  # an interrupted run writes its summary too
    return EvalRun(name or (file.parent.name if file.name == SUMMARY_FILE else file.stem), file.parent, summary,
                   chains, finished)


def _chains(records: list[dict], file: Path) -> dict[Episode, ChainResult]:
    chains = {}
    for i, record in enumerate(records):
        try:
            chain = chain_from_record(record)
        except (KeyError, TypeError, ValueError) as exc:
            raise ComparisonError(f"{file}: chain {i + 1} is not a chain record ({exc!r})") from None
        if chain.subtasks:
            chains[(chain.seed, chain.tasks[0])] = chain
    return chains


def _unfinished_run(path: Path, name: str) -> EvalRun:
    """The figures eval.json would hold for the chains journalled so far."""
    try:
        settings = json.loads((path / RUN_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ComparisonError(f"{path / RUN_FILE}: no such file, so {path / CHAINS_FILE} has no settings to compare "
                              "under") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ComparisonError(f"{path / RUN_FILE}: not readable ({exc})") from None
    missing = [k for k in ("variant", "timing", "latency_s", "time_limit_s") if k not in settings]
    if missing:
        raise ComparisonError(f"{path / RUN_FILE}: not an evaluation run's settings (no {', '.join(missing)})")
    chains = _chains(read_jsonl(path / CHAINS_FILE), path / CHAINS_FILE)
    if not chains:
        raise ComparisonError(f"{path / CHAINS_FILE}: no finished chain yet")
    length = max(len(c.tasks) for c in chains.values())
    figures = {**settings, **summary(list(chains.values()), length), "policy_latency_s": settings["latency_s"],
               "seed": min(seed for seed, _ in chains), "chain_results": []}
    return EvalRun(name, path, figures, chains, finished=False)


def on_episodes(run: EvalRun, episodes: set[Episode]) -> EvalRun:
    """`run` scored on `episodes` alone: its per-task counts, average length and success-after recomputed."""
    chains = {key: chain for key, chain in run.chains.items() if key in episodes}
    length = run.summary["chain_length"]
    return EvalRun(run.name, run.path, {**run.summary, **summary(list(chains.values()), length)}, chains, run.finished)


@dataclass(frozen=True)
class Claim:
    """`better` solves more episodes than `worse` (on `tasks` alone, when given): run names of one comparison."""

    better: str
    worse: str
    tasks: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> Claim:
        """'A>B' or 'A>B@task,task' (names as the comparison's runs are named)."""
        pair, at, tasks = text.partition("@")
        better, sep, worse = (part.strip() for part in pair.partition(">"))
        if not sep or not better or not worse or ">" in worse:
            raise ComparisonError(f"claim {text!r}: write it as BETTER>WORSE or BETTER>WORSE@TASK,TASK")
        task_names = tuple(t.strip() for t in tasks.split(",") if t.strip())
        if at and not task_names:
            raise ComparisonError(f"claim {text!r}: no task after '@'")
        return cls(better, worse, task_names)

    def __str__(self) -> str:
        return f"{self.better} > {self.worse}" + (f" on {', '.join(self.tasks)}" if self.tasks else "")


def discordant(a: dict[Episode, bool], b: dict[Episode, bool], episodes) -> tuple[int, int]:
    """Of `episodes`, how many only `a` solved and how many only `b` solved (the pairs McNemar's test counts)."""
    return sum(a[e] and not b[e] for e in episodes), sum(b[e] and not a[e] for e in episodes)


def holm_adjusted(p_values: list[float]) -> list[float]:
    """Holm's step-down correction: each p scaled so that every claim judged at ALPHA keeps the chance of any false
    verdict among them at ALPHA."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted, running = [0.0] * len(p_values), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def judge_claims(runs: list[EvalRun], claims: list[Claim]) -> list[dict]:
    """Each claim on the episodes both runs attempted (its tasks' episodes alone, when it names tasks)."""
    by_name = {run.name: run for run in runs}
    tasks = {task for run in runs for _, task in run.chains}
    results = []
    for claim in claims:
        for name in (claim.better, claim.worse):
            if name not in by_name:
                raise ComparisonError(f"claim {str(claim)!r}: no run is named {name!r} (runs: {', '.join(by_name)})")
        unknown = [t for t in claim.tasks if t not in tasks]
        if unknown:
            raise ComparisonError(f"claim {str(claim)!r}: no episode of {', '.join(unknown)} (tasks: "
                                  f"{', '.join(sorted(tasks))})")
        better, worse = by_name[claim.better].first_subtask, by_name[claim.worse].first_subtask
        episodes = [e for e in better if e in worse and (not claim.tasks or e[1] in claim.tasks)]
        only_better, only_worse = discordant(better, worse, episodes)
        results.append({"claim": str(claim), "better": claim.better, "worse": claim.worse, "tasks": list(claim.tasks),
                        "episodes": len(episodes), "better_successes": sum(better[e] for e in episodes),
                        "worse_successes": sum(worse[e] for e in episodes), "only_better_solved": only_better,
                        "only_worse_solved": only_worse, "mcnemar_p": mcnemar_exact_p(only_better, only_worse)})
    for result, p in zip(results, holm_adjusted([r["mcnemar_p"] for r in results])):
        seen = result["only_better_solved"] - result["only_worse_solved"]
        if p < ALPHA:
            verdict = "holds" if seen > 0 else "reversed"
        else:
            verdict = "undecided: " + ("same direction" if seen > 0 else "opposite direction" if seen < 0 else "tie")
        result.update(mcnemar_p=rounded_p(result["mcnemar_p"]), holm_p=rounded_p(p), verdict=verdict)
    return results


def check_comparable(runs: list[EvalRun]) -> None:
    if len(runs) < 2:
        raise ComparisonError("give at least two evaluation runs to compare")
    first = runs[0]
    for key in PROTOCOL:
        values = {r.name: r.summary[key] for r in runs}
        if len({json.dumps(v) for v in values.values()}) > 1:
            raise ComparisonError(f"the runs differ in {key}: " + ", ".join(f"{n} {v!r}" for n, v in values.items()))
    for run in runs[1:]:
        if set(run.first_subtask) != set(first.first_subtask):
            only_first = sorted(set(first.first_subtask) - set(run.first_subtask))
            only_this = sorted(set(run.first_subtask) - set(first.first_subtask))
            raise ComparisonError(
                f"{run.name} and {first.name} did not attempt the same episodes: {len(only_first)} only in "
                f"{first.name} (e.g. {only_first[:2]}), {len(only_this)} only in {run.name} (e.g. {only_this[:2]}); "
                "evaluate both with the same --seed, --chains and --tasks (an unfinished run resumes with --out), or "
                "compare them on the episodes both attempted (--common)")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate: sound at 0/n and n/n, where the normal one collapses."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: of the discordant episodes, how unlikely a split this uneven is if either
    policy were as likely to be the one that solved it."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def compare(runs: list[EvalRun], common: bool = False, claims: list[Claim] = ()) -> dict:
    """The table of `runs` (the first is the reference); `common`: on the episodes every one of them attempted;
    `claims`: tested on the same episodes (judge_claims)."""
    if common and runs:
        episodes = set.intersection(*(set(r.chains) for r in runs))
        if not episodes:
            raise ComparisonError("the runs have no episode in common: " + ", ".join(r.name for r in runs))
        runs = [on_episodes(r, episodes) for r in runs]
    check_comparable(runs)
    reference, reference_solved = runs[0], runs[0].first_subtask
    tasks = sorted({t for r in runs for t in r.summary["per_task"]})
    rows = []
    for run in runs:
        outcomes = run.first_subtask
        solved = sum(outcomes.values())
        n = len(outcomes)
        lo, hi = wilson_interval(solved, n)
        row = {"name": run.name, "path": str(run.path), "checkpoint": run.summary.get("checkpoint", ""),
               "finished": run.finished,
               "episodes": n, "successes": solved, "success": round(solved / n, 4) if n else 0.0,
               "ci95": [round(lo, 4), round(hi, 4)], "avg_len": run.summary["avg_len"],
               "success_after": run.summary.get("success_after", []),
               "per_task": {t: {k: run.summary["per_task"].get(t, {}).get(k, 0) for k in ("successes", "episodes")}
                            for t in tasks},
               "node": {k: run.summary.get(k) for k in NODE_FIGURES}}
        if run is not reference:
            only_this, only_ref = discordant(outcomes, reference_solved, outcomes)
            row["against_reference"] = {"reference": reference.name, "only_this_solved": only_this,
                                        "only_reference_solved": only_ref,
                                        "mcnemar_p": rounded_p(mcnemar_exact_p(only_this, only_ref))}
        rows.append(row)
    protocol = {k: reference.summary[k] for k in PROTOCOL}
    return {"protocol": {**protocol, "seed": reference.summary.get("seed"), "episodes": len(reference.first_subtask)},
            "common_episodes_only": common, "tasks": tasks, "runs": rows, "claims": judge_claims(runs, list(claims))}


def markdown(table: dict) -> str:
    """The per-task table (successes / episodes per run), the totals with their intervals, and the paired tests."""
    runs = table["runs"]
    lines = []
    if table.get("common_episodes_only"):
        unfinished = [r["name"] for r in runs if not r["finished"]]
        lines += [f"On the {table['protocol']['episodes']} episodes every run attempted"
                  + (f" (unfinished: {', '.join(unfinished)})" if unfinished else "") + ":", ""]
    lines += ["| task | " + " | ".join(f"`{r['name']}`" for r in runs) + " |",
             "|---|" + "---|" * len(runs)]
    for task in table["tasks"]:
        cells = [f"{r['per_task'][task]['successes']} / {r['per_task'][task]['episodes']}" for r in runs]
        lines.append(f"| `{task}` | " + " | ".join(cells) + " |")
    lines.append("| **all** | " + " | ".join(
        f"**{r['successes']} / {r['episodes']} = {r['success']:.2f}** [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
        for r in runs) + " |")
    if table["protocol"]["chain_length"] > 1:
        lines.append("| average length | " + " | ".join(f"{r['avg_len']:.2f}" for r in runs) + " |")
    if any(v is not None for r in runs for v in r["node"].values()):
        lines.append("| policy latency p50 / p99 (ms) | " + " | ".join(
            _node_cell(r, "latency_p50_ms", "latency_p99_ms") for r in runs) + " |")
        lines.append("| executor holds: for a late chunk / all | " + " | ".join(
            _node_cell(r, "late_chunk_holds", "executor_holds") for r in runs) + " |")
    paired = [r for r in runs if "against_reference" in r]
    if paired:
        ref = runs[0]["name"]
        lines.append(f"| against `{ref}`: solved only by this / only by `{ref}`, exact McNemar p | - | " + " | ".join(
            f"{r['against_reference']['only_this_solved']} / {r['against_reference']['only_reference_solved']}, "
            + format_p_value(r['against_reference']['mcnemar_p']) for r in paired) + " |")
    if table.get("claims"):
        lines += ["", markdown_claims(table["claims"])]
    return "\n".join(lines)


def _node_cell(row: dict, *keys: str) -> str:
    return " / ".join("-" if row["node"].get(k) is None else f"{row['node'][k]:g}" for k in keys)


def markdown_claims(claims: list[dict]) -> str:
    """One row per claim: its episodes, both runs' successes, the discordant pairs, both p-values and the verdict."""
    lines = ["| claim | episodes | successes | solved by one only | exact McNemar p | Holm p | verdict |",
             "|---|---|---|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {c['claim']} | {c['episodes']} | {c['better_successes']} / {c['worse_successes']} | "
                     f"{c['only_better_solved']} / {c['only_worse_solved']} | {format_p_value(c['mcnemar_p'])} | "
                     f"{format_p_value(c['holm_p'])} | {c['verdict']} |")
    lines += ["", "In each claim, successes and solved-by-one-only are the run named first / the run named second. "
                  f"Holm's correction is over the {len(claims)} claim(s) of this table; a verdict is at the "
                  f"{ALPHA:.0%} level after it."]
    return "\n".join(lines)


def rounded_p(p: float) -> float:
    """p to four decimals, or to two significant digits where four decimals would make it 0."""
    return round(p, 4) if p >= 0.0005 else float(f"{p:.2g}")


def format_p_value(p: float) -> str:
    """p to three decimals; one that would round to 0.000 is printed with its exponent (p = 1.8e-04)."""
    return f"p = {p:.3f}" if p >= 0.0005 else f"p = {p:.1e}"


def write_bars(table: dict, path: Path) -> Path:
    """Per-task success of every run, grouped by task, each bar with its Wilson 95 % interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, tasks = table["runs"], [*table["tasks"], "all"]
    height = 0.8 / len(runs)
    fig, ax = plt.subplots(figsize=(9, 0.55 * len(tasks) * max(1.0, len(runs) / 3) + 1.5))
    for i, run in enumerate(runs):
        counts = [(run["per_task"][t]["successes"], run["per_task"][t]["episodes"]) for t in table["tasks"]]
        counts.append((run["successes"], run["episodes"]))
        rates = [s / n if n else 0.0 for s, n in counts]
        intervals = [wilson_interval(s, n) for s, n in counts]
        errors = [[r - lo for r, (lo, _) in zip(rates, intervals)], [hi - r for r, (_, hi) in zip(rates, intervals)]]
        ys = [k + i * height for k in range(len(tasks))]
        ax.barh(ys, rates, height=height, xerr=errors, capsize=2, label=run["name"], error_kw={"lw": 0.8})
    ax.set_yticks([k + height * (len(runs) - 1) / 2 for k in range(len(tasks))], tasks)
    ax.set_xlim(0, 1)
    ax.set_xlabel("success rate (bars: Wilson 95 % interval)")
    protocol = table["protocol"]
    ax.set_title(f"variant {protocol['variant']}, {protocol['episodes']} episodes per run, seeds from "
                 f"{protocol['seed']}")
    ax.invert_yaxis()
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
