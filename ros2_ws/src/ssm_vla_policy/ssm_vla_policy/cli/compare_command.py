"""`ssm-vla compare`: evaluation runs of the same episodes side by side, with intervals and paired tests."""

from __future__ import annotations

import argparse
from pathlib import Path

from ssm_vla.cli.output import CliError, CommandResult
from ssm_vla_policy.eval_comparison import Claim, ComparisonError, compare, load_run, markdown, write_bars


def _handler(args: argparse.Namespace) -> CommandResult:
    names = args.names.split(",") if args.names else [None] * len(args.runs)
    if len(names) != len(args.runs):
        raise CliError(f"--names gives {len(names)} names for {len(args.runs)} runs", exit_code=2)
    try:
        claims = [Claim.parse(text) for text in args.claim]
        table = compare([load_run(path, name) for path, name in zip(args.runs, names)], common=args.common,
                        claims=claims)
    except ComparisonError as exc:
        raise CliError(str(exc), exit_code=2) from None
    table["markdown"] = text = markdown(table)
    if args.figure:
        table["figure"] = str(write_bars(table, Path(args.figure)))
        text += f"\n\nfigure: {table['figure']}"
    return CommandResult(table, text)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "compare", parents=[common], help="evaluation runs of the same episodes side by side",
        description="Compare `ssm-vla eval` runs that attempted the same episodes (same variant, seeds, tasks, chain "
                    "length, timing, inference cost and time limit; anything else is refused, naming the setting): "
                    "per-task successes, each total with its Wilson 95 % interval, and each run against the first "
                    "episode by episode (exact McNemar test). Prints a markdown table.")
    parser.add_argument("runs", nargs="+", metavar="EVAL_DIR", help="`ssm-vla eval --out` directories; the first is "
                                                                     "the reference")
    parser.add_argument("--names", help="comma-separated names for the runs (default: their directory names)")
    parser.add_argument("--common", action="store_true",
                        help="compare on the episodes every run attempted, each run's figures recomputed from those "
                             "alone (for a run stopped early: a directory with only chains.jsonl is read as far as it "
                             "got)")
    parser.add_argument("--claim", action="append", default=[], metavar="BETTER>WORSE[@TASK,...]",
                        help="test that run BETTER solves more of the shared episodes than run WORSE (of those tasks' "
                             "episodes alone, after '@'); names as --names gives them. Repeatable: each claim gets "
                             "its exact McNemar p, Holm-corrected over all the claims, and a verdict at the 5 %% "
                             "level (holds, reversed, undecided)")
    parser.add_argument("--figure", metavar="FILE.png", help="also draw the per-task rates with their intervals")
    parser.set_defaults(handler=_handler)
