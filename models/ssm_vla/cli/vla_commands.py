"""`ssm-vla train vla` and `ssm-vla vla visualize|validate|export|bench`: SSM-VLA training, checks and timing.

Thin: the logic is in ssm_vla.vla (ROS-free). Refusals of the input (a missing or mismatched F-LAM, a dataset
without depth, an instruction too long for the text encoder, a bad config) exit 2; a run that stops (NaN) exits 1.
"""

from __future__ import annotations

import argparse
import contextlib

from ssm_vla.cli.output import CliError, CommandResult, machine, reported
from ssm_vla.cli.run_arguments import add_train_command, reporting_rank, resolved_configs, run_report


def _input_errors():
    from ssm_vla.data.dataset import DatasetError
    from ssm_vla.encoders import EncoderError
    from ssm_vla.vla.config import VlaConfigError
    from ssm_vla.vla.data import VlaDataError
    from ssm_vla.vla.spec import DeploymentMismatchError

    return (VlaConfigError, VlaDataError, DeploymentMismatchError, DatasetError, EncoderError)


def _reported():
    """Input refusals exit 2, other failures (a stopped run) 1, each as one line."""
    from safetensors import SafetensorError
    from ssm_vla.lam.config import LamError
    from ssm_vla.vla.config import VlaError

    stack = contextlib.ExitStack()
    stack.enter_context(reported((VlaError, LamError, SafetensorError)))
    stack.enter_context(reported(_input_errors(), exit_code=2))  # inner: the input errors are VlaErrors too
    return stack


def _train(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.vla.train import finite_figures, resolve_run_config, train_vla

    with _reported():
        vla, train = resolved_configs(args, resolve_run_config, "tiny, paper, baseline_act", exit_code=2)
        result = train_vla(vla, train, args.data, args.out, lam=args.lam, resume=args.resume, until=args.until,
                           progress=not args.no_progress, device=args.device)
    if not reporting_rank():
        return CommandResult(None)  # torchrun: rank 0 reports for the run
    data, f = run_report(result, finite_figures(result.figures))
    text = (f"trained {f('steps')}/{f('total_steps')} steps -> {result.checkpoint}\n"
            f"  loss {f('loss_first')} -> {f('loss_last')}; val action MSE {f('val_action_mse')} (mean-chunk baseline "
            f"{f('val_action_mse_mean_baseline')}); latent accuracy {f('val_latent_accuracy')} (majority "
            f"{f('val_latent_accuracy_majority_baseline')}); next-frame PSNR {f('val_psnr_next_rgb')} dB (copy "
            f"{f('val_psnr_next_rgb_copy_baseline')} dB); depth AbsRel {f('val_next_depth_absrel')}; "
            f"{f('samples_per_s')} samples/s\n  curves: {result.run_dir / 'curves.png'}")
    return CommandResult(data, text)


def _visualize(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.vla.visualize import visualize

    with _reported():
        out = visualize(args.ckpt, args.data, args.out, window=args.window, split=args.split, lam=args.lam)
    return CommandResult({"ok": True, **out.mapping()}, f"wrote {out.path} (episode {out.episode}, step {out.t})")


def _validate(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.vla.train import finite_figures, validate_checkpoint

    with _reported():
        figures = finite_figures(validate_checkpoint(args.ckpt, args.data, windows=args.windows, split=args.split,
                                                     lam=args.lam, progress=not args.json))
    s = args.split
    lines = [f"{figures['windows']} {s} windows of {args.data}, checkpoint {figures['checkpoint']}"]
    for key in ("action_mse", "action_mse_zero_noise", "action_mse_mean_baseline", "latent_accuracy",
                "latent_accuracy_majority_baseline", "psnr_next_rgb", "psnr_next_rgb_copy", "next_depth_absrel"):
        if figures.get(f"{s}_{key}") is not None:
            lines.append(f"  {key:<36} {figures[f'{s}_{key}']:.4f}")
    quartiles = [(figures.get(f"{s}_psnr_next_rgb_motion_q{q}"), figures.get(f"{s}_psnr_next_rgb_copy_motion_q{q}"))
                 for q in range(1, 5)]
    if all(p is not None and c is not None for p, c in quartiles):
        lines.append("  psnr_next_rgb by scene motion (q1 stillest .. q4), predicted / copy: "
                     + ", ".join(f"{p:.2f} / {c:.2f}" for p, c in quartiles)
                     + f"; beats copying on {figures[f'{s}_psnr_next_rgb_beats_copy_fraction']:.0%} of windows")
    return CommandResult({"ok": True, **figures}, "\n".join(lines))


def _export(args: argparse.Namespace) -> CommandResult:
    from ssm_vla.vla.pretrained import export_policy

    with _reported():
        out = export_policy(args.ckpt, args.out)
    size = sum(f.stat().st_size for f in out.iterdir())
    return CommandResult({"ok": True, "out": str(out), "bytes": size},
                         f"exported {args.ckpt} for inference into {out} ({size / 1e6:.1f} MB: config.json, "
                         "model.safetensors, trainer.json)")


def bench(args: argparse.Namespace) -> CommandResult:
    """Batch-1 inference per stage, eager and compiled (`ssm-vla vla bench`, also `ssm-vla bench policy`)."""
    from ssm_vla.vla.bench import bench_policy
    from ssm_vla.vla.config import VlaError

    presets = ["tiny", "baseline_act"] + (["paper"] if args.paper else [])
    modes = (False,) if args.no_compile else (False, True)
    try:
        data = bench_policy(presets, args.ckpt, iterations=args.iterations, threads=args.threads, compile_modes=modes,
                            device=args.device)
    except VlaError as exc:
        raise CliError(str(exc), exit_code=2) from None
    data["machine"] = machine()
    lines = [f"threads {data['threads']}, device {data['device']}"]
    for name, fig in data["policies"].items():
        lines.append(f"  {name:<28} total p50 {fig['total_ms']['p50']:7.2f} ms (p99 {fig['total_ms']['p99']:.2f}); "
                     f"encode {fig['encode_ms_per_image']['p50']:.2f} ms/image, trunk {fig['trunk_ms']['p50']:.2f}, "
                     f"head {fig['head_ms']['p50']:.2f}")
    return CommandResult(data, "\n".join(lines))


def add_bench_arguments(parser: argparse.ArgumentParser, prefix: str = "") -> None:
    """The policy benchmark's options; `prefix` ("policy: ") marks them where a parser holds other benchmarks."""
    parser.add_argument("--ckpt", help=f"{prefix}a trained VLA run instead of the presets (random weights)")
    parser.add_argument("--paper", action="store_true", help=f"{prefix}also the paper preset (CPU cost only)")
    parser.add_argument("--iterations", type=int, default=50, help=f"{prefix}timed decisions per policy (default 50)")
    parser.add_argument("--threads", type=int, default=0, help=f"{prefix}torch threads (default: torch's)")
    parser.add_argument("--device", default="cpu", help=f"{prefix}torch device (default cpu)")
    parser.add_argument("--no-compile", action="store_true", help=f"{prefix}eager only (torch.compile takes ~20 s)")


def add_train_parser(models: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = add_train_command(
        models, common, "vla", help="train SSM-VLA (or the ACT baseline) on a dataset with an F-LAM's tokens",
        description="Train an SSM-VLA policy: the F-LAM's tokens of the dataset are exported on the way in (or "
                    "reused), the frozen features cached; progress bar, validation against the baselines, "
                    "checkpoints in OUT/checkpoints (OUT/last = the last good one), OUT/metrics.jsonl and "
                    "OUT/curves.png. The same command under `torchrun --nproc_per_node=K` trains data parallel.",
        presets="tiny, paper, baseline_act", set_examples="vla.trunk.layers=4, vla.optim.lr=3e-4, train.val_every=50",
        ablations="no_lam, lam_one_frame, causal, no_depth", handler=_train)
    parser.add_argument("--lam", help="F-LAM run directory whose tokens the latent plan predicts (needed unless the "
                                      "config has no latent stage: no_lam, baseline_act)")


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("vla", parents=[common], help="look at a trained SSM-VLA",
                                   description="Checks of a trained SSM-VLA policy.")
    commands = parser.add_subparsers(dest="vla_command", metavar="ACTION", required=True)
    run = argparse.ArgumentParser(add_help=False)  # what both checks read: a checkpoint on a dataset split
    run.add_argument("--ckpt", required=True, help="VLA run directory or checkpoint directory")
    run.add_argument("--data", required=True, help="dataset directory")
    run.add_argument("--lam", help="F-LAM run for the plan's targets and decodes (default: the one the checkpoint "
                                   "was trained with)")
    run.add_argument("--split", default="val", choices=["val", "train"])
    vis = commands.add_parser(
        "visualize", parents=[common, run], help="the paper's latent figure, the VisualCoT frame and the chunk",
        description="For one validation window: the current frame, the ground-truth future keyframes, their F-LAM "
                    "decodes from the ground-truth tokens and from the VLA's predicted tokens and the difference; "
                    "the VisualCoT frame (RGB and depth) beside the real one; the predicted chunk against the "
                    "executed actions.")
    vis.add_argument("--out", required=True, help="FILE.png")
    vis.add_argument("--window", type=int, default=0, help="which window of the split (its index; default 0)")
    vis.set_defaults(handler=_visualize)
    val = commands.add_parser(
        "validate", parents=[common, run], help="the offline figures of a trained run on a dataset split",
        description="Validation figures (the ones training reports, against the same baselines) of a checkpoint on "
                    "a dataset's validation (or training) split: every window, or --windows of them spread evenly.")
    val.add_argument("--windows", type=int, default=0, help="windows to evaluate, spread over the split (0 = all)")
    val.set_defaults(handler=_validate)
    export = commands.add_parser(
        "export", parents=[common], help="a run's weights and config alone, for deployment or bundling",
        description="Copy a VLA checkpoint's weights, config and deployment spec into a new directory without the "
                    "optimiser and RNG state: what the policy node and `ssm-vla eval` load (models/pretrained/NAME "
                    "for a bundled policy).")
    export.add_argument("--ckpt", required=True, help="VLA run directory or checkpoint directory")
    export.add_argument("--out", required=True, help="new directory")
    export.set_defaults(handler=_export)
    timing = commands.add_parser(
        "bench", parents=[common], help="batch-1 inference per stage (encode per image, trunk, head, total), eager "
                                        "and compiled",
        description="Batch-1 SSM-VLA inference on this machine: the tiny preset and the ACT baseline with random "
                    "weights (or a trained run), p50/p99 per stage, eager and under torch.compile. Needs no ROS.")
    add_bench_arguments(timing)
    timing.set_defaults(handler=bench)
