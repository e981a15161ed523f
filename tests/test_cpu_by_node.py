"""tools/experiments/cpu_by_node.py: the CPU of each node a command starts, summed per executable."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "experiments" / "cpu_by_node.py"
BUSY = "import time\nend = time.process_time() + 1.0\nwhile time.process_time() < end:\n    pass\n"


def test_a_node_the_command_runs_is_reported_with_its_cpu_seconds_and_the_exit_code_is_kept(tmp_path):
    node = tmp_path / "lib" / "ssm_vla_policy" / "busy_node"
    node.parent.mkdir(parents=True)
    node.write_text(BUSY + "raise SystemExit(3)\n")
    done = subprocess.run([sys.executable, str(TOOL), sys.executable, str(node)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 3, done.stderr
    (line,) = [row for row in done.stderr.splitlines() if "busy_node" in row]
    assert 0.4 <= float(line.split()[-1]) <= 1.5


def test_without_a_command_it_prints_its_usage_and_exits_2():
    done = subprocess.run([sys.executable, str(TOOL)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "cpu_by_node.py ssm-vla eval" in done.stderr
