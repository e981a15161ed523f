"""`ssm-vla graph`, `ssm-vla launch` and `ssm-vla demo`: the node graph, printed or started."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

from ssm_vla.config import to_mapping
from ssm_vla.cli.output import CliError, CommandResult
from ssm_vla_policy.graph import PROFILES, Graph, GraphOptions, build_graph


def _add_graph_options(parser: argparse.ArgumentParser, default_profile: str = "sim") -> None:
    # One option per GraphOptions field, so the CLI, the launch file and the graph never disagree.
    defaults = GraphOptions(profile=default_profile)
    for f in dataclasses.fields(GraphOptions):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        if isinstance(default, bool):
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default)
        elif f.name == "profile":
            parser.add_argument(flag, dest=f.name, choices=PROFILES, default=default, help="which graph to start")
        elif isinstance(default, (int, float)):
            parser.add_argument(flag, dest=f.name, type=type(default), default=default, help=f"(default: {default!r})")
        else:
            parser.add_argument(flag, dest=f.name, default=default, help=f"(default: {default!r})")


def _options(args: argparse.Namespace) -> GraphOptions:
    return GraphOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(GraphOptions)})


def describe_graph(graph: Graph) -> str:
    lines = [f"node graph '{graph.profile}' ({len(graph.nodes)} nodes, in start order):"]
    if graph.cell_params:
        lines.append(f"  cell params file  {graph.cell_params} (loaded first; the parameters below win)")
    for spec in graph.nodes:
        lines.append(f"  {spec.name:<18} ros2 run {spec.package} {spec.executable}")
        for key, value in spec.parameters.items():
            lines.append(f"  {'':<18}   param {key} = {value!r}")
        for source, target in spec.remappings:
            lines.append(f"  {'':<18}   remap {source} -> {target}")
    return "\n".join(lines)


def _graph_handler(args: argparse.Namespace) -> CommandResult:
    if args.params:
        from ssm_vla.config import parameters_markdown, parameters_of

        from ssm_vla_policy.parameters import installed_node_parameters

        nodes = installed_node_parameters()
        data = {"ok": True, "nodes": {name: [dataclasses.asdict(info) for info in parameters_of(cls)]
                                      for name, cls in nodes.items()}}
        return CommandResult(data, parameters_markdown(nodes))
    graph = build_graph(_options(args))
    return CommandResult({"ok": True, **to_mapping(graph)}, describe_graph(graph))


def _start(graph: Graph, run_dir: Path, duration_s: float | None):
    # Imported here: `graph` must work without a ROS graph.
    from ssm_vla_policy.launcher import CellParamsError, supervisor_for

    try:
        supervisor = supervisor_for(graph, run_dir, echo=sys.stderr)
    except (LookupError, CellParamsError) as exc:
        raise CliError(str(exc), exit_code=2) from None
    print(describe_graph(graph), file=sys.stderr)
    print(f"logs: {supervisor.log_dir}", file=sys.stderr)
    started = time.monotonic()
    result = supervisor.run(duration_s)
    return result, time.monotonic() - started, supervisor.log_dir


def _run_dir(args: argparse.Namespace) -> Path:
    if args.run_dir:
        return Path(args.run_dir)
    return Path(tempfile.mkdtemp(prefix="ssm-vla-run-"))


def _launch_handler(args: argparse.Namespace) -> CommandResult:
    graph = build_graph(_options(args))
    result, elapsed, log_dir = _start(graph, _run_dir(args), args.duration)
    data = {"ok": result.ok, "stopped_by": result.reason, "elapsed_s": round(elapsed, 2),
            "returncodes": result.returncodes, "logs": str(log_dir)}
    if not result.ok:
        data["error"] = result.exits[0].describe().splitlines()[0]
        for exit_ in result.exits:
            print(exit_.describe(), file=sys.stderr)
    text = f"graph stopped ({result.reason}) after {elapsed:.1f} s; exit codes: {result.returncodes}"
    return CommandResult(data, text, exit_code=0 if result.ok else 1)


def _demo_handler(args: argparse.Namespace) -> CommandResult:
    """The main job on its defaults: the bundled policy drives the sim arm through one task, closed loop."""
    from ssm_vla_policy.cli.eval_command import policy_for_graph

    checkpoint, camera_size = policy_for_graph(args.checkpoint)
    from ssm_vla_policy.eval_report import write_rollout_gif, write_rollout_strip
    from ssm_vla_policy.evaluation import EvalLimits, plan_chains, run_chains_on_graph

    try:
        chain = plan_chains(1, 1, args.variant, args.seed, [args.task])[0]
    except ValueError as exc:
        raise CliError(str(exc), exit_code=2) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    graph = build_graph(GraphOptions(profile="sim", timing_mode="lockstep", checkpoint=str(checkpoint),
                                     scene_variant=args.variant, camera_size=camera_size,
                                     publish_visual_cot=True, instruction_from_episode=True, robot_model=False))
    print(describe_graph(graph), file=sys.stderr)
    print(f"instruction: {chain.instructions[0]!r} (task {chain.tasks[0]}, variant {args.variant}, seed {args.seed})",
          file=sys.stderr)
    kept: dict = {}
    started = time.monotonic()
    try:
        run = run_chains_on_graph(graph, [chain], out / "run", EvalLimits(sim_s_per_subtask=args.time_limit),
                                  capture=True, on_subtask=lambda _, sub, frames: kept.update(sub=sub, frames=frames))
    except LookupError as exc:
        raise CliError(str(exc)) from None
    elapsed = time.monotonic() - started
    expected = [spec.name for spec in graph.nodes]
    seen = [n for n in expected if n in run.nodes_seen]
    sub, frames = kept.get("sub"), kept.get("frames") or []
    files = {}
    if sub is not None and frames:
        files["gif"] = str(write_rollout_gif(frames, sub.instruction, sub.success, out / "rollout.gif"))
        files["strip"] = str(write_rollout_strip(frames, sub.instruction, sub.success, out / "rollout.png"))
    latency = run.figures.latency()
    ok = run.error is None and sub is not None
    data = {"ok": ok, "checkpoint": str(checkpoint), "task": chain.tasks[0], "instruction": chain.instructions[0],
            "variant": args.variant, "seed": args.seed, "success": bool(sub and sub.success),
            "sim_s": sub.sim_s if sub else None, "nodes_up": seen, **latency,
            "late_chunk_holds": run.figures.late_chunk_holds, **files, "elapsed_s": round(elapsed, 1),
            "logs": str(run.log_dir)}
    lines = [f"demo: the sim graph with {checkpoint.name}, closed loop, lock-step ({elapsed:.0f} s)",
             f"  nodes up: {', '.join(seen)}" + (f" (missing: {', '.join(n for n in expected if n not in seen)})"
                                                 if len(seen) < len(expected) else ""),
             f"  instruction: {chain.instructions[0]!r}"]
    if sub is not None:
        lines.append(f"  result: {'SUCCESS' if sub.success else 'FAILED (time limit)'} after {sub.sim_s:.1f} s of sim "
                     "time")
    if latency["chunks"]:
        lines.append(f"  policy latency (observation -> chunk): p50 {latency['latency_p50_ms']:.1f} ms, p99 "
                     f"{latency['latency_p99_ms']:.1f} ms over {latency['chunks']} chunks")
    if files:
        lines.append(f"  rollout: {files['strip']} (frames) and {files['gif']} (animation)")
    if run.error:
        data["error"] = run.error
        lines.append(f"stopped early: {run.error} (logs: {run.log_dir})")
    return CommandResult(data, "\n".join(lines), exit_code=0 if ok else 1)


def register_graph(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    graph = subparsers.add_parser("graph", parents=[common], help="print the node graph a profile starts",
                                  description="Print nodes, parameters and remappings of a graph profile.")
    _add_graph_options(graph)
    graph.add_argument("--params", action="store_true",
                       help="instead: every installed node's parameters (default, range, description), as the "
                            "markdown table docs/PARAMETERS.md holds")
    graph.set_defaults(handler=_graph_handler)


def register_launch(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    launch = subparsers.add_parser(
        "launch", parents=[common], help="start a node graph as supervised processes (Ctrl-C stops it)",
        description="Start a node graph as supervised processes: the pip venv's `ros2 launch`. "
        "A node that dies is reported with its exit code and last log lines, and the graph is stopped.",
    )
    _add_graph_options(launch)
    launch.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    launch.add_argument("--run-dir", default="", help="where parameters and per-node logs go (default: a temp dir)")
    launch.set_defaults(handler=_launch_handler)


def register_demo(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    from ssm_vla.vla.pretrained import DEFAULT_POLICY

    demo = subparsers.add_parser(
        "demo", parents=[common], help="the bundled policy drives the sim arm through one task, closed loop",
        description="Start the simulation graph (bridge, camera ingest, executor, policy node with the bundled "
                    "SSM-VLA) in lock-step, give the policy one task's instruction, and report what came up, whether "
                    "the task succeeded and the policy's latency; write the rollout as a PNG strip and a GIF.",
    )
    demo.add_argument("--checkpoint", default=DEFAULT_POLICY, help=f"policy (default: the bundled {DEFAULT_POLICY})")
    demo.add_argument("--task", default="put_ball_in_box", help="task of the suite (default put_ball_in_box)")
    demo.add_argument("--variant", default="A", help="scene variant (default A)")
    demo.add_argument("--seed", type=int, default=100_000, help="episode seed (default 100000; never a training seed)")
    demo.add_argument("--time-limit", type=float, default=20.0, help="sim seconds before the task counts as failed")
    demo.add_argument("--out", default="demo-output", help="where the rollout pictures and logs go (default "
                                                           "./demo-output)")
    demo.set_defaults(handler=_demo_handler)
