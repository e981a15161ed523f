"""CPU seconds (user + sys) of each ROS node a command starts, summed per executable: where a graph's time goes.

    .venv/bin/python tools/experiments/cpu_by_node.py ssm-vla eval --variant B --chain-length 1 --chains 3 --seed 300500

Run it with the project's .venv python (it reads /proc through ssm_vla_policy.process_stats.process_sample). It samples
/proc every 0.5 s while the command runs and keeps each node process's last reading, so a process that
lives less than one interval is missed and the last half second of each one is not counted. Linux only.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from ssm_vla_policy.process_stats import process_sample

NODE_DIRS = ("/lib/piper_sim_bridge/", "/lib/ssm_vla_policy/")  # where the packages' console scripts are installed


def node_cpu_seconds() -> dict[int, tuple[str, float]]:
    """Every running node process: pid -> (executable name, CPU seconds so far)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:  # ended between the listing and the read
            continue
        script = next((a.decode() for a in argv[:2] if any(d.encode() in a for d in NODE_DIRS)), None)
        sample = process_sample(int(entry.name)) if script is not None else None
        if sample is not None:  # None: it ended meanwhile
            found[int(entry.name)] = (script.rsplit("/", 1)[-1], sample[1])
    return found


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    last: dict[int, tuple[str, float]] = {}
    command = subprocess.Popen(argv)
    try:
        while command.poll() is None:
            last.update(node_cpu_seconds())
            time.sleep(0.5)
    except KeyboardInterrupt:
        command.wait()
    totals: dict[str, float] = {}
    for name, seconds in last.values():
        totals[name] = totals.get(name, 0.0) + seconds
    print("CPU s by node (user + sys):", file=sys.stderr)
    for name, seconds in sorted(totals.items(), key=lambda item: -item[1]):
        print(f"  {name:24s} {seconds:8.1f}", file=sys.stderr)
    return command.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
