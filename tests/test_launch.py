"""`ssm-vla launch` and `ssm-vla demo` start the real node graph and stop it cleanly."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from cli_helpers import single_json_object, ssm_vla
from conftest import VENV_BIN
from ros_helpers import wait_for_node

pytestmark = pytest.mark.ros


def children_of(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def test_demo_runs_the_bundled_policy_closed_loop_and_says_where_the_rollout_is(tmp_path):
    done = ssm_vla("demo", "--out", str(tmp_path), "--json", timeout=400)
    result = single_json_object(done.stdout)
    assert done.returncode == 0, done.stderr[-3000:]
    assert set(result["nodes_up"]) == {"piper_sim_bridge", "camera_ingest", "executor", "policy"}
    assert result["checkpoint"].endswith("ssm-vla-tiny-abc") and result["instruction"]
    assert isinstance(result["success"], bool) and 0 < result["sim_s"] <= 20.0 + 0.5
    assert result["chunks"] > 0 and 0 < result["latency_p50_ms"] <= result["latency_p99_ms"]
    assert Path(result["strip"]).is_file() and Path(result["gif"]).is_file()
    assert (tmp_path / "run" / "logs" / "policy.log").is_file()


def test_sigint_stops_the_graph_and_every_node_exits_zero(tmp_path, processes, ros_node):
    launcher = processes.start([VENV_BIN / "ssm-vla", "launch", "--profile", "robot", "--run-dir", tmp_path, "--json"])
    for name in ("camera_ingest", "executor", "robot_state", "policy"):
        assert wait_for_node(ros_node, name, timeout_s=40), f"{name} never came up"
    nodes = children_of(launcher.pid)
    assert len(nodes) == 4

    launcher.send_signal(signal.SIGINT)
    out, err = launcher.communicate(timeout=30)

    result = single_json_object(out)
    assert launcher.returncode == 0, err
    assert result["stopped_by"] == "signal"
    assert result["returncodes"] == {"camera_ingest": 0, "executor": 0, "robot_state": 0, "policy": 0}
    assert children_of(launcher.pid) == [] and not any(Path(f"/proc/{pid}").exists() for pid in nodes)


def test_a_node_that_dies_is_reported_with_exit_code_and_last_log_lines(tmp_path, processes, ros_node):
    launcher = processes.start([VENV_BIN / "ssm-vla", "launch", "--profile", "robot", "--run-dir", tmp_path, "--json"])
    for name in ("camera_ingest", "executor", "policy"):
        assert wait_for_node(ros_node, name, timeout_s=40), f"{name} never came up"
    executor_pid = next(pid for pid in children_of(launcher.pid)
                        if "executor" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace"))
    time.sleep(0.5)  # let its start-up log line through
    os.kill(executor_pid, signal.SIGKILL)
    out, err = launcher.communicate(timeout=30)

    assert launcher.returncode == 1
    result = single_json_object(out)
    assert result["error"] == "node 'executor' was killed by SIGKILL; last log lines:"
    assert "node 'executor' was killed by SIGKILL" in err
    assert "executor up" in err.split("was killed by SIGKILL", 1)[1]  # its last log line is quoted
    assert result["returncodes"]["policy"] == 0 and result["returncodes"]["camera_ingest"] == 0
