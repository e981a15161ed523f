"""The fault run as a person reads it: a markdown table (scenario, promise, observed, pass) and, per scenario,
a plot of the executor's joint commands with the fault's window shaded."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_scenario(result, path: Path) -> Path | None:
    trace = result.trace
    if not trace.get("times"):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    times, commands = np.asarray(trace["times"]), np.asarray(trace["commands"])
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
    for j in range(6):
        ax.plot(times, commands[:, j], lw=1, label=f"joint{j + 1}")
    start, end = trace["fault"]
    ax.axvspan(start, end if end > start else start + 0.02, color="red", alpha=0.15, label="fault")
    for t in trace["violations"][:50]:
        ax.axvline(t, color="black", lw=0.5)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("command (rad)")
    ax.set_title(f"{result.name}: {result.verdict}", fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def markdown_table(results: dict) -> str:
    lines = ["| scenario | promise | observed | pass |", "|---|---|---|---|"]
    for name, r in results.items():
        verdict = {"PASS": "yes", "INCONCLUSIVE": "inconclusive", "FAIL": "**no**"}[r.verdict]
        lines.append(f"| {name} | {r.promise} | {r.observed} | {verdict} |")
    return "\n".join(lines) + "\n"


def write_report(directory: Path, results: dict, logs: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    parts = ["# Fault run\n", f"Logs: `{logs}`\n", markdown_table(results)]
    for name, result in results.items():
        image = plot_scenario(result, directory / f"{name}.png")
        if image is not None:
            parts.append(f"\n## {name}\n\n![{name}]({image.name})\n")
    path = directory / "faults.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
