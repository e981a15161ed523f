"""What every `ssm-vla train <model>` shares: its arguments, config resolution and the run's report."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import Any

from ssm_vla.cli.output import CliError


def add_train_command(models: argparse._SubParsersAction, common: argparse.ArgumentParser, name: str, *,
                      help: str, description: str, presets: str, set_examples: str, ablations: str,
                      handler: Callable) -> argparse.ArgumentParser:
    """`ssm-vla train NAME`: --config/--set/--ablation and the run arguments every trainer takes."""
    parser = models.add_parser(name, parents=[common], help=help, description=description)
    parser.add_argument("--config", help=f"preset ({presets}) or a YAML file {{preset, {name}: {{...}}, train: {{...}}}}")
    parser.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                        help=f"override one field, e.g. {set_examples} (repeatable)")
    parser.add_argument("--ablation", action="append", metavar="NAME",
                        help=f"the paper's ablations: {ablations} (repeatable)")
    add_run_arguments(parser)
    parser.set_defaults(handler=handler)
    return parser


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="dataset directory (ssm-vla dataset build)")
    parser.add_argument("--out", required=True, help="run directory (new, or an existing run with --resume)")
    parser.add_argument("--steps", type=int, help="total optimiser steps (<model>.optim.total_steps; the schedule "
                                                  "follows)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--until", type=int, metavar="STEP",
                        help="stop after STEP (a checkpoint is written); continue later with --resume")
    parser.add_argument("--device", help="cpu, cuda, cuda:0 (default: cuda when available)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def resolved_configs(args: argparse.Namespace, resolve: Callable, presets: str, exit_code: int = 1) -> tuple[Any, Any]:
    """(model config, train config) from --config/--set/--ablation/--steps; (None, None) to resume with the
    checkpoint's own."""
    if args.config is None and not args.resume:
        raise CliError(f"--config is needed (a preset: {presets}; or a YAML file) unless --resume", exit_code)
    if args.config is not None:
        return resolve(args.config, args.set or (), args.ablation or (), args.steps)
    if args.set or args.ablation or args.steps:
        raise CliError("--set, --ablation and --steps need --config (with --resume: the same config as the run)",
                       exit_code)
    return None, None


def reporting_rank() -> bool:
    """Rank 0 reports for a torchrun run; the other ranks print nothing."""
    return int(os.environ.get("RANK", "0")) == 0


def run_report(result, figures: dict[str, Any]) -> tuple[dict[str, Any], Callable[[str], str]]:
    """The --json object of a finished run, and a formatter of its figures for the text report."""
    data = {"ok": True, "run": str(result.run_dir), "checkpoint": str(result.checkpoint),
            "curves": str(result.run_dir / "curves.png"), "metrics": str(result.run_dir / "metrics.jsonl"), **figures}

    def f(key: str) -> str:
        value = figures.get(key)
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    return data, f
