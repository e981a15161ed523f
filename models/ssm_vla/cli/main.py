"""`ssm-vla`: entry point and dispatch. The commands that need no ROS (dataset, train, lam, vla) are built in; every
other command is registered by its package in the `ssm_vla.cli` entry-point group (name: the command; value: a
function `register(subparsers, common)` that adds exactly that command), the way ros2cli takes its verbs: the robot
stack (ssm_vla_policy) adds doctor, graph, launch, demo, bench, collect, eval and faults, the simulator
check-tasks. So a pip install of ssm-vla-models alone has a working `ssm-vla` for data and training, and a
registered command whose package does not import (half-installed, or hidden) still appears and says so in one
line."""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
from collections.abc import Sequence

from ssm_vla.cli import dataset_commands, lam_commands, train_commands, vla_commands
from ssm_vla.cli.output import CliError, CommandResult, json_stdout, write_json

_BUILT_IN = (dataset_commands, train_commands, lam_commands, vla_commands)
PLUGIN_GROUP = "ssm_vla.cli"


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--json", action="store_true", help="print exactly one JSON object on stdout; logs go to stderr"
    )
    parser = argparse.ArgumentParser(
        prog="ssm-vla",
        description="SSM-VLA on the AgileX Piper: set-up checks, the node graph, demo, data, training, evaluation.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _BUILT_IN:
        module.register(subparsers, common)
    for entry in sorted(importlib.metadata.entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
        try:
            register = entry.load()
        except ImportError as exc:
            _register_unavailable(subparsers, entry, exc)
        else:
            register(subparsers, common)
    return parser


def _register_unavailable(subparsers: argparse._SubParsersAction, entry, exc: ImportError) -> None:
    package = entry.module.split(".")[0]
    reason = (f"`ssm-vla {entry.name}` needs the package {package}, which does not import ({exc}): build it "
              "(`make setup`, or colcon build it into your workspace)")

    def unavailable(args: argparse.Namespace) -> CommandResult:
        raise CliError(reason, exit_code=2)

    parser = subparsers.add_parser(entry.name, help=f"(unavailable: {package} does not import)", add_help=False)
    parser.add_argument("rest", nargs=argparse.REMAINDER)
    parser.add_argument("--json", action="store_true")
    parser.set_defaults(handler=unavailable)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"ssm-vla {args.command}"
    if args.json:
        with json_stdout() as out:
            result = _run(args, name)
            if result.data is not None:  # None: a torchrun rank other than 0, which leaves the report to rank 0
                write_json(out, result.data)
    else:
        result = _run(args, name)
        if result.text:
            print(result.text)
    return result.exit_code


def _run(args: argparse.Namespace, name: str) -> CommandResult:
    try:
        return args.handler(args)
    except CliError as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else "failed"
        print(f"{name}: error: {reason}", file=sys.stderr)
        return CommandResult({"ok": False, "error": reason}, exit_code=exc.exit_code)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return CommandResult({"ok": False, "error": "interrupted"}, exit_code=130)


if __name__ == "__main__":
    sys.exit(main())
