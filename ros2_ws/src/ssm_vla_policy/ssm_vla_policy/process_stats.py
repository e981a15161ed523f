"""What /proc says about one process: its resident memory and the CPU time it has used.

Kept apart from the soak run and the benches that read it, so that a bench imports nothing heavier than os.
"""

from __future__ import annotations

import os

_PAGE = os.sysconf("SC_PAGE_SIZE")
_TICKS = os.sysconf("SC_CLK_TCK")


def process_sample(pid: int) -> tuple[float, float] | None:
    """(resident set in MB, CPU seconds used so far) of a process, from /proc; None once it is gone."""
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as f:
            rss_pages = int(f.read().split()[1])
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # the command name may hold spaces and ')'
        return rss_pages * _PAGE / 2**20, (int(fields[11]) + int(fields[12])) / _TICKS  # utime + stime
    except (OSError, IndexError, ValueError):
        return None
