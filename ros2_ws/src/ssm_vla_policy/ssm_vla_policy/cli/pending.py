"""Subcommands whose pipelines are not part of this release yet.

They exist now so that the command set, `--help` and the failure convention are fixed; each fails
with a one-line reason naming the work it waits for, rather than pretending to succeed.
"""

from __future__ import annotations

import argparse

from ssm_vla_policy.cli.output import CliError

PENDING = {
    "eval": ("closed-loop sim evaluation of a policy: tasks, task chains, success rates", "sim-in-the-loop evaluation"),
}


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    for name, (summary, waits_for) in PENDING.items():
        parser = subparsers.add_parser(
            name, parents=[common], help=f"{summary} (not in this release)", description=f"{summary}."
        )
        parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        parser.set_defaults(handler=_not_yet(name, waits_for))


def _not_yet(name: str, waits_for: str):
    def handler(args: argparse.Namespace):
        raise CliError(f"'{name}' is not available in this release: it needs {waits_for}", exit_code=2)

    return handler
