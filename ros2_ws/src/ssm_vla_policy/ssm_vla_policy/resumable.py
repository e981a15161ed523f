"""A long run's output directory that the same command, run again, goes on from (eval's chains, collect's episodes).

It holds the settings the run was started with, and one JSON line per finished item, appended as each finishes, so
a kill loses at most the item under way. A rerun with other settings is refused naming them: its items would not
add up with the ones already there. ROS-free.
"""

from __future__ import annotations

import json
from pathlib import Path


class SettingsMismatch(ValueError):
    """The directory holds a run started with other settings."""


def read_jsonl(path: Path) -> list[dict]:
    """Every complete JSON line of `path` (none if it does not exist); a last line cut short by a kill is skipped."""
    if not path.is_file():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def append_jsonl(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")


class ResumableRun:
    def __init__(self, out: Path, settings: dict, settings_file: str, results_file: str, what: str = "a run"):
        """Open (or start) the run in `out`; SettingsMismatch if it was started with other `settings`. `what`
        names the run in that error ("an evaluation run")."""
        self.out = out
        self.results = out / results_file
        out.mkdir(parents=True, exist_ok=True)
        stored = out / settings_file
        if stored.exists():
            before = json.loads(stored.read_text(encoding="utf-8"))
            changed = [f"{k}: {before.get(k)!r} there, {v!r} now" for k, v in settings.items() if before.get(k) != v]
            if changed:
                raise SettingsMismatch(f"{out} holds {what} with other settings ({'; '.join(changed)}); use "
                                       "another --out")
        else:
            stored.write_text(json.dumps(settings, indent=1), encoding="utf-8")

    def finished(self) -> list[dict]:
        """The items finished so far, in the order they finished."""
        return read_jsonl(self.results)

    def add(self, record: dict) -> None:
        append_jsonl(self.results, record)
