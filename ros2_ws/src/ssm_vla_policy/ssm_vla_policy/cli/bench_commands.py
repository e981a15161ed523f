"""`ssm-vla bench <target>`: performance figures as JSON, one module per benchmark (bench_<target>.py).
Timings live here, not in tests."""

from __future__ import annotations

import argparse
import importlib

from ssm_vla.cli.output import CommandResult, machine
from ssm_vla.cli.vla_commands import add_bench_arguments

TARGETS = {
    "sim": "the PyBullet bridge: lock-step real-time factor, camera and joint-state rates, command latency",
    "executor": "the trajectory executor: command-stream period, cycle compute time, IK success, watchdog hold, "
                "tracking error in the sim",
    "record": "the episode recorder: frames published vs recorded at 2 x RGB-D x 30 Hz (224x224, 480x640), "
              "recorder CPU, bytes per second",
    "transport": "observation latency, camera stamp to an Observation subscriber, 2 x RGB-D 480x640 at 30 Hz, "
                 "with and without the Fast DDS shared-memory profile",
    "policy": "batch-1 SSM-VLA inference per stage (encode per image, trunk, head, total; p50/p99), eager and "
              "compiled, for the tiny preset and its ACT baseline (or --ckpt; --paper adds the paper preset); the same "
              "as `ssm-vla vla bench`, which needs no ROS",
}
# Each benchmark's module and function (imported on use: some need ROS, torch or the simulator, none need all).
RUNNERS = {
    "sim": ("ssm_vla_policy.cli.bench_sim", "bench_sim"),
    "executor": ("ssm_vla_policy.cli.bench_executor", "bench_executor"),
    "record": ("ssm_vla_policy.cli.bench_record", "run"),
    "transport": ("ssm_vla_policy.cli.bench_transport", "run"),
    "policy": ("ssm_vla.cli.vla_commands", "bench"),
}


def _handler(args: argparse.Namespace) -> CommandResult:
    module, function = RUNNERS[args.target]
    result = getattr(importlib.import_module(module), function)(args)
    if isinstance(result, CommandResult):
        return result
    data = {"machine": machine(), **result}
    return CommandResult(data, "\n".join(f"{k:<28} {v}" for k, v in data.items()))


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser("bench", parents=[common], help="print performance figures as JSON",
                                   description="Measure and print performance figures. Targets: " +
                                   "; ".join(f"{k}: {v}" for k, v in TARGETS.items()))
    parser.add_argument("target", choices=list(TARGETS), help="what to measure")
    parser.add_argument("--duration", type=float, default=5.0, help="measurement window per figure, s (default 5)")
    parser.add_argument("--trials", type=int, default=10, help="command-latency trials (default 10)")
    parser.add_argument("--shm-only", action="store_true", help="transport: skip the run with default transports")
    parser.add_argument("--trigger", choices=("timer", "joint_state"), default="timer",
                        help="executor: what runs its control cycle (default: its 200 Hz control thread)")
    parser.add_argument("--priority", type=int, default=50,
                        help="executor: SCHED_FIFO priority its processes run at (chrt), its control thread 10 above; "
                             "0 = normal (default 50)")
    add_bench_arguments(parser, prefix="policy: ")
    parser.set_defaults(handler=_handler)
