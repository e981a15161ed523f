"""Evaluation runs side by side (ROS-free): the same episodes scored for several policies, with the uncertainty.

    runs = [load_run("evals/vla-tiny-A-single"), load_run("evals/vla-act-A-single")]
    table = compare(runs)          # refuses runs that did not attempt the same episodes, naming the setting
    print(markdown(table)); write_bars(table, Path("compare.png"))

Runs compare only when they attempted the same chains (seeds and tasks) under the same protocol (variant,
chain length, timing, inference cost, time limit). Each rate comes with its Wilson 95 % interval. Because the runs
share their episodes, each run is also compared with the first (the reference) episode by episode: the exact
McNemar test on the episodes that only one of the two solved. An episode here is a chain's first subtask, which is
the whole episode with --chain-length 1.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

# Settings of `ssm-vla eval` that change what an episode is; runs that differ in one do not compare.
PROTOCOL = ("variant", "chain_length", "timing", "policy_latency_s", "time_limit_s")
Z_95 = 1.959964  # two-sided 95 % normal quantile


class ComparisonError(ValueError):
    """Runs that cannot be compared, or a run directory that is not an evaluation (names the file or setting)."""


@dataclass(frozen=True)
class EvalRun:
    name: str
    path: Path
    summary: dict  # eval.json
    first_subtask: dict[tuple[int, str], bool]  # (chain seed, first task) -> its first subtask succeeded


def load_run(path: str | Path, name: str | None = None) -> EvalRun:
    """An `ssm-vla eval --out` directory (or its eval.json)."""
    path = Path(path)
    file = path / "eval.json" if path.is_dir() else path
    try:
        summary = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ComparisonError(f"{file}: no such file (give the --out directory of a finished `ssm-vla eval`)") \
            from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ComparisonError(f"{file}: not a readable evaluation summary ({exc})") from None
    missing = [k for k in (*PROTOCOL, "chain_results", "per_task", "avg_len") if k not in summary]
    if missing:
        raise ComparisonError(f"{file}: not an `ssm-vla eval` summary (no {', '.join(missing)})")
    outcomes = {}
    for chain in summary["chain_results"]:
        if chain.get("subtasks"):
            outcomes[(int(chain["seed"]), chain["tasks"][0])] = bool(chain["subtasks"][0]["success"])
    return EvalRun(name or (file.parent.name if file.name == "eval.json" else file.stem), file.parent, summary,
                   outcomes)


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
                "evaluate both with the same --seed, --chains and --tasks (an unfinished run resumes with --out)")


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


def compare(runs: list[EvalRun]) -> dict:
    check_comparable(runs)
    reference = runs[0]
    tasks = sorted({t for r in runs for t in r.summary["per_task"]})
    rows = []
    for run in runs:
        solved = sum(run.first_subtask.values())
        n = len(run.first_subtask)
        lo, hi = wilson_interval(solved, n)
        row = {"name": run.name, "path": str(run.path), "checkpoint": run.summary.get("checkpoint", ""),
               "episodes": n, "successes": solved, "success": round(solved / n, 4) if n else 0.0,
               "ci95": [round(lo, 4), round(hi, 4)], "avg_len": run.summary["avg_len"],
               "success_after": run.summary.get("success_after", []),
               "per_task": {t: {k: run.summary["per_task"].get(t, {}).get(k, 0) for k in ("successes", "episodes")}
                            for t in tasks}}
        if run is not reference:
            only_this = sum(run.first_subtask[e] and not reference.first_subtask[e] for e in run.first_subtask)
            only_ref = sum(reference.first_subtask[e] and not run.first_subtask[e] for e in run.first_subtask)
            row["against_reference"] = {"reference": reference.name, "only_this_solved": only_this,
                                        "only_reference_solved": only_ref,
                                        "mcnemar_p": round(mcnemar_exact_p(only_this, only_ref), 4)}
        rows.append(row)
    protocol = {k: reference.summary[k] for k in PROTOCOL}
    return {"protocol": {**protocol, "seed": reference.summary.get("seed"), "episodes": len(reference.first_subtask)},
            "tasks": tasks, "runs": rows}


def markdown(table: dict) -> str:
    """The per-task table (successes / episodes per run), the totals with their intervals, and the paired tests."""
    runs = table["runs"]
    lines = ["| task | " + " | ".join(f"`{r['name']}`" for r in runs) + " |",
             "|---|" + "---|" * len(runs)]
    for task in table["tasks"]:
        cells = [f"{r['per_task'][task]['successes']} / {r['per_task'][task]['episodes']}" for r in runs]
        lines.append(f"| `{task}` | " + " | ".join(cells) + " |")
    lines.append("| **all** | " + " | ".join(
        f"**{r['successes']} / {r['episodes']} = {r['success']:.2f}** [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
        for r in runs) + " |")
    if table["protocol"]["chain_length"] > 1:
        lines.append("| average length | " + " | ".join(f"{r['avg_len']:.2f}" for r in runs) + " |")
    paired = [r for r in runs if "against_reference" in r]
    if paired:
        ref = runs[0]["name"]
        lines.append(f"| against `{ref}`: solved only by this / only by `{ref}`, exact McNemar p | - | " + " | ".join(
            f"{r['against_reference']['only_this_solved']} / {r['against_reference']['only_reference_solved']}, "
            + format_p_value(r['against_reference']['mcnemar_p']) for r in paired) + " |")
    return "\n".join(lines)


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
