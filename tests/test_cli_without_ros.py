"""`ssm-vla` for data and training needs no ROS: with every ROS package hidden (a pip install of models/ alone, no
built workspace), the host and its ROS-free commands work, and the commands that need the graph say so in one
line."""

from __future__ import annotations

import json

import pytest
from cli_helpers import without_ros
from synthetic_bags import Recipe, write_episode

@pytest.mark.parametrize("args", [("--help",), ("dataset", "--help"), ("train", "lam", "--help"),
                                  ("train", "vla", "--help"), ("lam", "--help"), ("vla", "--help"),
                                  ("vla", "bench", "--help")])
def test_the_ros_free_commands_run_without_ros(args, tmp_path):
    done = without_ros(*args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("usage: ssm-vla")


def test_a_dataset_is_built_and_a_lam_trained_on_it_without_ros(tmp_path):
    for i in range(4):
        write_episode(tmp_path / "bags" / f"ep{i}", Recipe(seed=i, size=(64, 64)))
    built = without_ros("dataset", "build", "bags", "--out", "ds", "--val-fraction", "0.25", "--json", cwd=tmp_path)
    assert built.returncode == 0, built.stderr[-2000:]
    assert json.loads(built.stdout)["episodes"] == 4
    small = ["lam.optim.batch_size=4", "train.val_every=10", "train.checkpoint_every=10", "train.val_batches=2",
             "train.keep_checkpoints=0", "train.threads=1"]
    trained = without_ros("train", "lam", "--config", "tiny", "--data", "ds", "--out", "run", "--steps", "2",
                           "--no-progress", *[a for s in small for a in ("--set", s)], "--json", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-2000:]
    result = json.loads(trained.stdout)
    assert result["ok"] is True and result["steps"] == 2 and (tmp_path / "run").is_dir()


@pytest.mark.parametrize("command", ["doctor", "graph", "eval"])
def test_a_command_that_needs_ros_says_which_package_in_one_line(command, tmp_path):
    done = without_ros(command, cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs the package ssm_vla_policy" in lines[0] and "Traceback" not in done.stderr


def test_the_ssm_vla_command_is_the_ros_free_package_s_console_script():
    import importlib.metadata

    scripts = {e.name: e.value for e in importlib.metadata.distribution("ssm-vla-models").entry_points
               if e.group == "console_scripts"}
    assert scripts == {"ssm-vla": "ssm_vla.cli.main:main"}
    workspace = {e.name for e in importlib.metadata.distribution("ssm_vla_policy").entry_points
                 if e.group == "console_scripts"}
    assert "ssm-vla" not in workspace
