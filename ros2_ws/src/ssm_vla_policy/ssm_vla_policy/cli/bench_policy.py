"""`ssm-vla bench policy`: batch-1 SSM-VLA inference per stage, eager and compiled."""

from __future__ import annotations

import argparse

from ssm_vla.cli.output import CliError, CommandResult, machine

def bench_policy_command(args: argparse.Namespace) -> CommandResult:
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
