"""`ssm-vla dataset build|info|view`: bags -> training data, and looking at it."""

from __future__ import annotations

import argparse
from pathlib import Path

from ssm_vla.action_space import ACTION_SPACES, DEFAULT_ACTION_SPACE
from ssm_vla.cli.output import CliError, CommandResult


def _build(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.data.dataset import DatasetConfig, DatasetError, build_dataset, find_bags

    try:
        bags = [bag for root in args.bags for bag in find_bags(root)]
        if not bags:
            raise CliError(f"no bags under {', '.join(args.bags)} (a bag is a directory holding an .mcap file)")
        config = DatasetConfig(action_space=args.action_space, control_period_s=args.control_period,
                               val_fraction=args.val_fraction, split_seed=args.split_seed)
        report = build_dataset(bags, args.out, config, progress=not args.json)
    except (DatasetError, ValueError) as exc:
        raise CliError(str(exc)) from None
    data = {"ok": True, "out": str(report.out), "bags": len(bags), "episodes": report.episodes,
            "frames": report.frames, "refused": report.refused}
    lines = [f"dataset {report.out}: {report.episodes} episode(s), {report.frames} frames from {len(bags)} bag(s)"]
    lines += [f"  refused: {line}" for line in report.refused]
    return CommandResult(data, "\n".join(lines))


def _open(path: str):
    from ssm_vla.data.dataset import Dataset, DatasetError

    try:
        return Dataset(path)
    except DatasetError as exc:
        raise CliError(str(exc)) from None


def _info(args: argparse.Namespace) -> CommandResult:
    info = _open(args.dataset).info()
    lines = [f"{info['path']}: {info['episodes']} episodes ({info['splits']['train']} train, "
             f"{info['splits']['val']} val), {info['frames']} frames, success rate {info['success_rate']:.2f}",
             f"  action space {info['action_space']}, control period {info['control_period_s']} s, cameras "
             + ", ".join(f"{c} {h}x{w}" for c, (h, w) in info["cameras"].items())]
    for task, t in info["per_task"].items():
        lines.append(f"  {task:<32} {t['episodes']:>4} episodes  {t['frames']:>6} frames  success {t['success_rate']:.2f}")
    if info["refused_bags"]:
        lines.append(f"  {info['refused_bags']} bag problem(s) when it was built: see dataset.json 'refused'")
    return CommandResult({"ok": True, **info}, "\n".join(lines))


def _view(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.data.dataset import DatasetError
    from ssm_vla.data.view import view_episode

    dataset = _open(args.dataset)
    try:
        out = view_episode(dataset, args.episode, args.out)
    except DatasetError as exc:
        raise CliError(str(exc)) from None
    return CommandResult({"ok": True, "episode": args.episode, "out": str(out)}, f"wrote {out}")


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("dataset", parents=[common], help="build datasets from bags, inspect and view them",
                                   description="Bags -> training data (build), and what is in a dataset (info, view).")
    commands = parser.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)

    build = commands.add_parser("build", parents=[common], help="convert episode bags into a dataset")
    build.add_argument("bags", nargs="+", help="bag directories, or directories holding bags")
    build.add_argument("--out", required=True, help="new dataset directory")
    build.add_argument("--action-space", default=DEFAULT_ACTION_SPACE, choices=sorted(ACTION_SPACES))
    build.add_argument("--control-period", type=float, default=0.1, help="policy step in seconds (default 0.1)")
    build.add_argument("--val-fraction", type=float, default=0.1, help="episodes held out for validation")
    build.add_argument("--split-seed", type=int, default=0)
    build.set_defaults(handler=_build)

    info = commands.add_parser("info", parents=[common], help="episodes, frames, per-task counts and success rates")
    info.add_argument("dataset", type=Path)
    info.set_defaults(handler=_info)

    view = commands.add_parser("view", parents=[common], help="contact sheet (.png) or video (.mp4) of an episode")
    view.add_argument("dataset", type=Path)
    view.add_argument("--episode", type=int, default=0)
    view.add_argument("--out", required=True, help="FILE.png or FILE.mp4")
    view.set_defaults(handler=_view)
