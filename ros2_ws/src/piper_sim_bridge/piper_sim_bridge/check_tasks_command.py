"""`ssm-vla check-tasks`: prove each task of the sim suite is solvable, with pictures.

The simulator's own command, registered with the `ssm-vla` tool through the `ssm_vla.cli` entry-point group
(setup.py), the way ros2cli takes its verbs from the packages that provide them: the robot stack's CLI has no
import of the simulator. Importing this module stays cheap (the tool loads it on every run); PyBullet comes in
only when the command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from ssm_vla.cli.output import CliError, CommandResult
from ssm_vla.tasks.planning import plan_episode
from ssm_vla.tasks.suite import load_suite


def _sim():
    from piper_sim_bridge import scripted, world

    return scripted, world


def _save_images(result, directory: Path, task: str) -> list[Path]:
    import cv2

    written = []
    directory.mkdir(parents=True, exist_ok=True)
    for moment, frames in result.frames.items():
        for camera, image in frames.items():
            rgb_path = directory / f"{task}_{moment}_{camera}_rgb.png"
            cv2.imwrite(str(rgb_path), image.rgb[..., ::-1])
            depth = image.depth
            valid = depth > 0
            scale = np.zeros_like(depth)
            if valid.any():
                lo, hi = np.percentile(depth[valid], [1, 99])
                scale[valid] = 1.0 - np.clip((depth[valid] - lo) / max(hi - lo, 1e-6), 0, 1)
            depth_path = directory / f"{task}_{moment}_{camera}_depth.png"
            cv2.imwrite(str(depth_path), cv2.applyColorMap((scale * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS))
            written += [rgb_path, depth_path]
    return written


def _contact_sheet(rows: dict[str, dict], path: Path) -> Path:
    """One row per task: start and end, scene and wrist camera, labelled."""
    import cv2

    tiles = []
    for task, frames in rows.items():
        cells = []
        for moment in ("start", "end"):
            for camera in ("scene", "wrist"):
                cell = np.ascontiguousarray(frames[moment][camera].rgb[..., ::-1])
                cv2.putText(cell, f"{moment} {camera}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
                cells.append(cell)
        row = np.concatenate(cells, axis=1)
        label = np.full((20, row.shape[1], 3), 32, np.uint8)
        cv2.putText(label, task, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        tiles.append(np.concatenate([label, row], axis=0))
    cv2.imwrite(str(path), np.concatenate(tiles, axis=0))
    return path


def _check_tasks(args: argparse.Namespace) -> CommandResult:
    from tqdm import tqdm

    scripted, world_module = _sim()
    suite = load_suite()
    try:
        suite.variant(args.variant)
        tasks = args.tasks.split(",") if args.tasks else list(suite.tasks)
        for task in tasks:
            suite.task(task)
    except KeyError as exc:
        raise CliError(str(exc.args[0])) from None
    if args.episodes_per_task < 1:
        raise CliError("--episodes-per-task must be at least 1")
    cameras = world_module.DEFAULT_CAMERAS
    if args.images:
        cameras = tuple(dataclasses.replace(c, width=args.image_size, height=args.image_size) for c in cameras)
    runner = scripted.ScriptedRunner(suite, world_module.PiperWorld(cameras=cameras))
    rates, failures, sheet_rows, written = {}, {}, {}, []
    image_dir = Path(args.images) / args.variant if args.images else None
    progress = tqdm(total=len(tasks) * args.episodes_per_task, desc=f"check-tasks {args.variant}", unit="episode",
                    file=sys.stderr, mininterval=1.0)
    solved_total = run_total = 0
    try:
        for task in tasks:
            solved = 0
            for episode in range(args.episodes_per_task):
                spec = plan_episode(suite, [task], args.seed + episode, args.variant)
                capture = image_dir is not None and episode == 0
                result = runner.run(spec, capture=capture)
                solved += result.success
                solved_total += result.success
                if not result.success:
                    failures.setdefault(task, []).append({"seed": spec.seed, "reason": result.failure or "not achieved"})
                if capture:
                    written += _save_images(result, image_dir, task)
                    sheet_rows[task] = result.frames
                run_total += 1
                progress.set_postfix(success=f"{solved_total / run_total:.2f}", refresh=False)
                progress.update()
            rates[task] = solved / args.episodes_per_task
    finally:
        progress.close()
    data = {"variant": args.variant, "split": suite.variant(args.variant).split,
            "episodes_per_task": args.episodes_per_task, "tasks": rates, "failures": failures}
    try:
        if args.chains:
            data["chains"] = _check_chains(runner, suite, args)
    finally:
        runner.world.close()
    lines = [f"variant {args.variant} ({data['split']}), {args.episodes_per_task} episode(s) per task:"]
    lines += [f"  {task:<26} {rate:.2f}" for task, rate in rates.items()]
    if args.chains:
        chains = data["chains"]
        lines.append(f"{chains['episodes']} chains of {chains['length']}: success by length "
                     f"{' '.join(f'{r:.2f}' for r in chains['success_by_length'])}, "
                     f"average length {chains['average_length']:.2f}")
    if image_dir is not None:
        sheet = _contact_sheet(sheet_rows, image_dir / f"check_tasks_{args.variant}.png")
        data["images"] = {"contact_sheet": str(sheet), "files": [str(p) for p in written]}
        lines.append(f"images: {sheet} (+{len(written)} per-camera RGB and depth files in {image_dir})")
    below = [t for t, r in rates.items() if r < args.min_rate]
    data["ok"] = not below
    if below:
        lines.append(f"below {args.min_rate}: {', '.join(below)}")
    return CommandResult(data, "\n".join(lines), exit_code=1 if below else 0)


def _check_chains(runner, suite, args: argparse.Namespace) -> dict:
    """CALVIN's measure: the fraction of chains whose first k subtasks all succeeded, k = 1..length."""
    from tqdm import tqdm

    lengths = []
    for i in tqdm(range(args.chains), desc=f"chains {args.variant}", unit="chain", file=sys.stderr, mininterval=1.0):
        result = runner.run(plan_episode(suite, [], args.seed + i, args.variant, chain_length=args.chain_length))
        lengths.append(sum(result.done))  # subtasks are done in order: the count is the chain's reach
    return {
        "episodes": args.chains,
        "length": args.chain_length,
        "success_by_length": [sum(n >= k for n in lengths) / len(lengths) for k in range(1, args.chain_length + 1)],
        "average_length": sum(lengths) / len(lengths),
    }


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "check-tasks", parents=[common], help="run the scripted solution of every sim task and report success rates",
        description="Run the scripted (privileged-state) solution of each task in the PyBullet suite through the "
        "driver interface, and report the success rate per task. Exits 1 if any task is below --min-rate.",
    )
    parser.add_argument("--episodes-per-task", type=int, default=5, help="episodes per task (default: 5)")
    parser.add_argument("--variant", default="A", help="scene variant: A, B, C (train) or D (test); default A")
    parser.add_argument("--tasks", default="", help="comma-separated task names (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode; episode i uses seed+i")
    parser.add_argument("--images", default="", help="save start/end pictures of each task's first episode here")
    parser.add_argument("--image-size", type=int, default=256, help="camera resolution for --images (default 256)")
    parser.add_argument("--chains", type=int, default=0, help="also run this many random task chains (default 0)")
    parser.add_argument("--chain-length", type=int, default=5, help="subtasks per chain (default 5)")
    parser.add_argument("--min-rate", type=float, default=0.9, help="success rate every task must reach (default 0.9)")
    parser.set_defaults(handler=_check_tasks)
