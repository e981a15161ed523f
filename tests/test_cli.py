"""The conventions every `ssm-vla` subcommand follows."""

from __future__ import annotations

import os

import pytest

from cli_helpers import single_json_object, ssm_vla

SUBCOMMANDS = ["doctor", "graph", "launch", "demo", "check-tasks", "bench", "collect", "train", "eval", "dataset", "lam"]
# A command that cannot run (here: a checkpoint that does not exist) says why in one line.
REFUSED = [("eval", "--checkpoint", "/nonexistent/run")]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_has_help(command):
    done = ssm_vla(command, "--help")
    assert done.returncode == 0
    assert done.stdout.startswith(f"usage: ssm-vla {command}")
    assert "--json" in done.stdout


@pytest.mark.parametrize("argv", REFUSED)
def test_a_command_that_cannot_run_fails_with_a_one_line_reason(argv):
    done = ssm_vla(*argv)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ssm-vla {argv[0]}: error: ") and "/nonexistent/run" in lines[0]
    assert done.stdout == ""


@pytest.mark.parametrize("argv", REFUSED)
def test_failure_under_json_is_still_exactly_one_object(argv):
    done = ssm_vla(*argv, "--json")
    assert done.returncode != 0
    result = single_json_object(done.stdout)
    assert result["ok"] is False and result["error"]


def test_graph_json_is_one_object_describing_the_nodes():
    result = single_json_object(ssm_vla("graph", "--profile", "robot", "--json").stdout)
    assert result["profile"] == "robot"
    assert [n["name"] for n in result["nodes"]] == ["camera_ingest", "executor", "robot_state", "policy"]


def test_graph_options_reach_the_nodes():
    result = single_json_object(ssm_vla("graph", "--checkpoint", "/ckpt/run", "--record", "--json").stdout)
    nodes = {n["name"]: n for n in result["nodes"]}
    assert nodes["policy"]["parameters"]["checkpoint"] == "/ckpt/run"
    assert "recorder" in nodes


def test_unknown_subcommand_is_a_usage_error():
    done = ssm_vla("fly")
    assert done.returncode == 2
    assert "invalid choice" in done.stderr


def test_json_mode_keeps_c_level_prints_off_stdout(capfd):
    from ssm_vla.cli.output import json_stdout, write_json

    with json_stdout() as out:
        os.write(1, b"a C library printing on fd 1\n")
        print("a Python print")
        write_json(out, {"ok": True})
    captured = capfd.readouterr()
    assert captured.out == '{"ok": true}\n'
    assert "a C library printing on fd 1" in captured.err and "a Python print" in captured.err
