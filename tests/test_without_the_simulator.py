"""The robot package installs and runs without the simulator: with piper_sim_bridge hidden, the commands a robot
needs work, and those that need the sim say so in one line."""

from __future__ import annotations

import subprocess

import pytest
from cli_helpers import ssm_vla_hiding

def _without_simulator(*args: str, tmp_path) -> subprocess.CompletedProcess:
    """The CLI with every import of piper_sim_bridge failing, as on a robot where it was never built."""
    return ssm_vla_hiding(("piper_sim_bridge",), *args, cwd=tmp_path, timeout=120)


@pytest.mark.parametrize("args", [("doctor",), ("graph", "--profile", "robot"), ("dataset", "--help"),
                                  ("train", "--help"), ("launch", "--profile", "robot", "--duration", "3")])
def test_what_a_robot_needs_works_without_the_simulator(args, tmp_path):
    done = _without_simulator(*args, tmp_path=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.parametrize("args", [("collect", "--all", "--episodes", "1", "--out", "bags"), ("eval", "--chains", "1"),
                                  ("check-tasks",), ("bench", "sim")])
def test_what_needs_the_simulator_says_so_in_one_line(args, tmp_path):
    done = _without_simulator(*args, tmp_path=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "needs the" in done.stderr and "package piper_sim_bridge" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_robot_stack_s_cli_imports_nothing_from_the_simulator():
    import ast
    from pathlib import Path

    package = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "ssm_vla_policy" / "ssm_vla_policy"
    importers = []
    for source in package.rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(name.split(".")[0] == "piper_sim_bridge" for name in names):
                importers.append(str(source.relative_to(package)))
    assert importers == []
