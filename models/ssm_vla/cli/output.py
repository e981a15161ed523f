"""The conventions every `ssm-vla` subcommand follows, wherever it is registered from (the robot stack, the simulator).

- `--json`: stdout carries exactly one JSON object; logs and progress go to stderr. C libraries
  that print on import (pybullet does) are caught too, because fd 1 itself is pointed at stderr.
- Failure: a non-zero exit with a one-line reason (raise CliError).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import platform
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, TextIO

from ssm_vla.stdio import stdout_to_stderr


class CliError(Exception):
    """A failure to report as one line and a non-zero exit."""

    def __init__(self, reason: str, exit_code: int = 1):
        super().__init__(reason)
        self.exit_code = exit_code


@contextlib.contextmanager
def reported(errors: tuple[type[BaseException], ...], exit_code: int = 1) -> Iterator[None]:
    """The library's refusals (`errors`) as a one-line CliError with `exit_code`."""
    try:
        yield
    except errors as exc:
        raise CliError(str(exc), exit_code) from None


@dataclass
class CommandResult:
    data: dict[str, Any] | None  # the --json object (None: print nothing, e.g. a torchrun rank other than 0)
    text: str = ""  # what a person reads without --json
    exit_code: int = 0


# With --json the JSON object goes to the real stdout and everything else to stderr.
json_stdout = stdout_to_stderr


def require_simulator(command: str) -> None:
    """A one-line error (exit 2) for a command that needs the PyBullet stand-in when its package is absent: the
    robot package installs and runs without it."""
    try:  # whether it is there, without importing it (and PyBullet with it)
        found = importlib.util.find_spec("piper_sim_bridge") is not None
        problem = "" if found else "no module named 'piper_sim_bridge'"
    except ImportError as exc:
        problem = str(exc)
    if problem:
        raise CliError(f"`ssm-vla {command}` needs the simulator package piper_sim_bridge, which is not installed "
                       f"({problem}): build it (`make setup`, or colcon build it into your workspace)", exit_code=2)


def machine() -> dict[str, Any]:
    """What a benchmark ran on, printed with its figures."""
    return {"cpus": os.cpu_count(), "machine": platform.machine(), "python": platform.python_version()}


def write_json(stream: TextIO, data: dict[str, Any]) -> None:
    stream.write(json.dumps(data, sort_keys=False, default=str) + "\n")
