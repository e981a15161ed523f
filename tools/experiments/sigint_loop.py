"""Start each node executable, wait until it is on the graph, SIGINT it, and count its exit codes: the test
`test_node_joins_the_graph_and_exits_zero_on_sigint` many times over, to catch a shutdown that fails once in hundreds.

    .venv/bin/python tools/experiments/sigint_loop.py --runs 700 --out /tmp/sigint-loop

Run it with the project's .venv python, from the repository root (it borrows the tests' helpers and isolation: its
own ROS_DOMAIN_ID, localhost discovery, a temporary ROS_LOG_DIR). Each node gets core dumps; a run that does not exit 0
keeps its directory under --out with the node's stderr and, where the kernel writes one there (core_pattern `core`),
its core, for `gdb -batch -ex "thread apply all bt" .venv/bin/python OUT/runNNNN/core`. RELIABILITY findings 19-20.
"""

from __future__ import annotations

import argparse
import random
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

# The nodes must get SIGINT's default disposition even when this runs as a background job (which ignores SIGINT,
# and a child would inherit that): with Python's own handler installed, exec gives the children the default.
signal.signal(signal.SIGINT, signal.default_int_handler)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
import conftest  # noqa: E402, F401  (the tests' isolation: a ROS_DOMAIN_ID of its own, localhost, a temp ROS_LOG_DIR)
import rclpy  # noqa: E402
from node_executables import NODE_EXECUTABLES  # noqa: E402
from ros_helpers import wait_for_node  # noqa: E402
from ssm_vla_ros.node_runtime import shut_down  # noqa: E402
from test_executables import ros2_run_path  # noqa: E402


def allow_core_dumps() -> None:
    resource.setrlimit(resource.RLIMIT_CORE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))


def one_run(watcher, package: str, executable: str, index: int, out: Path, max_delay_s: float) -> tuple[int, bool]:
    """(exit code, whether it failed) of one start and SIGINT. A failure (never seen on the graph, an exit code other
    than 0 or a traceback) keeps its directory."""
    name = f"{executable}_sigint_loop_{index}"
    where = out / f"run{index:04d}"
    where.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([str(ros2_run_path(package, executable)), "--ros-args", "-r", f"__node:={name}"], cwd=where,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=allow_core_dumps)
    seen = wait_for_node(watcher, name, timeout_s=30)
    time.sleep(random.uniform(0.0, max_delay_s))  # the test signals as soon as it sees the node; vary the moment
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        err += "\n[killed: still running 30 s after the SIGINT]"
    failed = proc.returncode != 0 or not seen or "Traceback" in err
    if failed:
        (where / "stderr.txt").write_text(f"seen on the graph: {seen}\n{err}")
    else:
        shutil.rmtree(where)
    return proc.returncode, failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=350, help="starts in all, the executables taken in turn")
    parser.add_argument("--out", type=Path, required=True, help="directory for the failed runs' stderr and cores")
    parser.add_argument("--max-delay", type=float, default=1.0, help="longest wait (s) between seen and SIGINT")
    args = parser.parse_args(argv)
    rclpy.init()
    watcher = rclpy.create_node("sigint_loop_watcher")
    counts: Counter = Counter()
    failures = 0
    try:
        for index in range(args.runs):
            package, executable = NODE_EXECUTABLES[index % len(NODE_EXECUTABLES)]
            code, failed = one_run(watcher, package, executable, index, args.out, args.max_delay)
            counts[code] += 1
            failures += failed
            if failed:
                print(f"{time.strftime('%H:%M:%S')} run {index} {executable}: exit {code}, failed: "
                      f"{args.out / f'run{index:04d}' / 'stderr.txt'}", flush=True)
            if index % 50 == 49:
                print(f"{time.strftime('%H:%M:%S')} {index + 1} runs, exit codes {dict(counts)}", flush=True)
    finally:
        watcher.destroy_node()
        shut_down()
    print(f"exit codes of {sum(counts.values())} runs: {dict(counts)}; {failures} failed")
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
