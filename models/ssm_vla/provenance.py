"""Which code produced a result: the git commit of this checkout, so a figure can be tied to the code that made it.

An evaluation or a training run that goes on across sessions may span commits; each of its records carries the
revision that wrote it, and its summary lists them all.
"""

from __future__ import annotations

import functools
import subprocess
from collections.abc import Iterable
from pathlib import Path

UNKNOWN = "unknown"  # not a git checkout (an installed package), or git is missing
NOT_RECORDED = "not recorded"  # a record written before records carried the code (key "code")
# models/ssm_vla/provenance.py: the checkout is two levels above the package.
_CHECKOUT = Path(__file__).resolve().parents[2]


def _git(checkout: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(checkout), *args], capture_output=True, text=True, check=True,
                          timeout=10).stdout.strip()


@functools.lru_cache(maxsize=4)
def code_revision(checkout: Path = _CHECKOUT) -> str:
    """The checkout's commit (12 hex digits), with "+dirty" when tracked files differ from it; UNKNOWN outside git.

    Cached: the code a process runs does not change under it (an edit takes effect on the next start).
    """
    try:
        commit = _git(checkout, "rev-parse", "--short=12", "HEAD")
        changed = _git(checkout, "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return UNKNOWN
    return commit + ("+dirty" if changed else "") if commit else UNKNOWN


def revisions_of(records: Iterable[dict]) -> list[str]:
    """The distinct code revisions of journalled records (their "code"), sorted: what produced a resumed result."""
    return sorted({r.get("code", NOT_RECORDED) for r in records})
