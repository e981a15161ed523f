"""`ssm-vla`: entry point and dispatch. Subcommands live in modules of their own: this package's, and those other
packages register in the `ssm_vla.cli` entry-point group (name: the command; value: a module with
`register(subparsers, common)`), as the simulator does for `check-tasks`. A registered module that does not import
(its package half-installed, or hidden) still gets its command, which says so in one line."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from collections.abc import Sequence

from ssm_vla_policy.cli import (
    bench_commands,
    collect_command,
    dataset_commands,
    doctor,
    eval_command,
    faults_command,
    graph_commands,
    lam_commands,
    train_commands,
    vla_commands,
)
from ssm_vla.cli_output import CliError, CommandResult, json_stdout, write_json

_MODULES = (doctor, graph_commands, bench_commands, collect_command, dataset_commands, train_commands,
            lam_commands, vla_commands, eval_command, faults_command)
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
    for module in _MODULES:
        module.register(subparsers, common)
    for entry in sorted(importlib.metadata.entry_points(group=PLUGIN_GROUP), key=lambda e: e.name):
        try:
            module = importlib.import_module(entry.value)
        except ImportError as exc:
            _register_unavailable(subparsers, entry, exc)
        else:
            module.register(subparsers, common)
    return parser


def _register_unavailable(subparsers: argparse._SubParsersAction, entry, exc: ImportError) -> None:
    package = entry.value.split(".")[0]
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
