"""`ssm-vla train lam` and `ssm-vla lam visualize|tokens|probe`: Farsighted-LAM training and its checks.

Thin: the logic is in ssm_vla.lam.train / visualize / tokens (ROS-free). Under `torchrun --nproc_per_node=K`
the same `train lam` command trains data parallel; only rank 0 prints (its --json object is the only one).
"""

from __future__ import annotations

import argparse

from ssm_vla.cli.output import CommandResult, reported
from ssm_vla.cli.run_arguments import add_train_command, reporting_rank, resolved_configs, run_report


def _errors():
    from safetensors import SafetensorError
    from ssm_vla.data.dataset import DatasetError
    from ssm_vla.lam.config import LamError

    return (LamError, DatasetError, SafetensorError)


def _train(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.lam.train import finite_figures, resolve_run_config, train_lam

    with reported(_errors()):
        lam, train = resolved_configs(args, resolve_run_config, "tiny, paper")
        result = train_lam(lam, train, args.data, args.out, resume=args.resume, until=args.until,
                           progress=not args.no_progress, device=args.device)
    if not reporting_rank():
        return CommandResult(None)  # torchrun: rank 0 reports for the run
    data, f = run_report(result, finite_figures(result.figures))
    text = (f"trained {f('steps')}/{f('total_steps')} steps -> {result.checkpoint}\n"
            f"  loss {f('loss_first')} -> {f('loss_last')}; val PSNR {f('val_psnr_rgb')} dB (copy baseline "
            f"{f('val_psnr_rgb_copy_baseline')} dB); depth AbsRel {f('val_depth_absrel')}; perplexity "
            f"{f('codebook_perplexity')}, codes used {f('codes_used')}/{f('codebook_size')}; action probe R^2 "
            f"{f('action_probe_r2')} (translation {f('action_probe_r2_translation')}, gripper "
            f"{f('action_probe_r2_gripper')}); {f('samples_per_s')} samples/s\n  curves: {result.run_dir / 'curves.png'}")
    return CommandResult(data, text)


def _visualize(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.lam.visualize import visualize

    with reported(_errors()):
        out = visualize(args.ckpt, args.data, args.out, windows=args.windows, split=args.split, camera=args.camera)
    return CommandResult({"ok": True, "out": str(out.path), "windows": out.windows, "camera": out.camera,
                          "psnr_rgb": out.psnr_rgb, "psnr_rgb_copy": out.psnr_rgb_copy},
                         f"wrote {out.path} ({len(out.windows)} windows, camera {out.camera})")


def _tokens(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.lam.tokens import export_tokens

    with reported(_errors()):
        report = export_tokens(args.ckpt, args.data, args.out, progress=not args.json)
    return CommandResult({"ok": True, **report}, f"wrote {report['tokens']} and {report['index']}: "
                                                 f"{report['windows']} windows of {report['episodes']} episodes")


def _probe(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.lam.train import finite_figures, probe_checkpoint

    with reported(_errors()):
        result = probe_checkpoint(args.ckpt, args.data, probe_windows=args.windows, progress=not args.json)
    figures = finite_figures(result.figures())
    groups = ", ".join(f"{name} {value:.3f}" for name, value in result.r2_groups.items())
    return CommandResult({"ok": True, "ckpt": args.ckpt, "data": args.data, **figures},
                         f"action probe R^2 on held-out episodes {result.r2:.3f} ({groups}); in-sample "
                         f"{result.r2_train:.3f}; ridge {result.ridge:g}; {result.train_windows} training / "
                         f"{result.val_windows} held-out windows")


def add_train_parser(models: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """`ssm-vla train lam` (the `train` group lives in train_commands)."""
    add_train_command(
        models, common, "lam", help="train the Farsighted-LAM (single process or under torchrun)",
        description="Train a Farsighted-LAM: progress bar, periodic validation, checkpoints in OUT/checkpoints "
                    "(OUT/last = the last good one), OUT/metrics.jsonl and OUT/curves.png. The same command "
                    "under `torchrun --nproc_per_node=K` trains data parallel.",
        presets="tiny, paper", set_examples="lam.future=1, lam.optim.lr=3e-4, train.val_every=50",
        ablations="one_frame (N=1), no_depth", handler=_train)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("lam", parents=[common], help="look at a trained Farsighted-LAM, export its tokens",
                                   description="Checks of a trained LAM: the reconstruction figure, token export.")
    commands = parser.add_subparsers(dest="lam_command", metavar="ACTION", required=True)
    vis = commands.add_parser(
        "visualize", parents=[common], help="the paper's figure: frames, futures, reconstructions, differences",
        description="Current frame, ground-truth future keyframes, their reconstructions from the encoded latent "
                    "tokens and the absolute differences, RGB and depth, for validation windows.")
    vis.add_argument("--ckpt", required=True, help="run directory (its last checkpoint) or a checkpoint directory")
    vis.add_argument("--data", required=True, help="dataset directory")
    vis.add_argument("--out", required=True, help="FILE.png")
    vis.add_argument("--windows", type=int, default=3, help="windows to draw (spread over the split)")
    vis.add_argument("--split", default="val", choices=["val", "train"])
    vis.add_argument("--camera", help="camera (default: the LAM's first)")
    vis.set_defaults(handler=_visualize)
    tok = commands.add_parser(
        "tokens", parents=[common], help="export the latent action tokens of every window of a dataset",
        description="Latent tokens (N x tokens_per_frame per window) of every episode: FILE (safetensors) + "
                    "FILE's .json index. Layout: docs/LAM.md 'Token export'.")
    tok.add_argument("--ckpt", required=True, help="run directory or checkpoint directory")
    tok.add_argument("--data", required=True, help="dataset directory")
    tok.add_argument("--out", required=True, help="FILE.safetensors (FILE.json is written beside it)")
    tok.set_defaults(handler=_tokens)
    probe = commands.add_parser(
        "probe", parents=[common], help="how much the latent tokens say about the recorded actions",
        description="A ridge probe from the one-hot latent tokens to the executed actions per keyframe interval, "
                    "fitted on the training episodes (ridge by leave-episodes-out cross-validation) and scored "
                    "(R^2) on the validation episodes, overall and per translation / rotation / gripper.")
    probe.add_argument("--ckpt", required=True, help="run directory or checkpoint directory")
    probe.add_argument("--data", required=True, help="dataset directory")
    probe.add_argument("--windows", type=int, default=2000, help="at most this many windows per split (0 = all)")
    probe.set_defaults(handler=_probe)
