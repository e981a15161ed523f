"""`ssm-vla graph`, `ssm-vla launch` and `ssm-vla demo`: the node graph, printed or started."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

from ssm_vla.config import to_mapping
from ssm_vla_policy.cli.output import CliError, CommandResult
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
    for spec in graph.nodes:
        lines.append(f"  {spec.name:<18} ros2 run {spec.package} {spec.executable}")
        for key, value in spec.parameters.items():
            lines.append(f"  {'':<18}   param {key} = {value!r}")
        for source, target in spec.remappings:
            lines.append(f"  {'':<18}   remap {source} -> {target}")
    return "\n".join(lines)


def _graph_handler(args: argparse.Namespace) -> CommandResult:
    graph = build_graph(_options(args))
    return CommandResult({"ok": True, **to_mapping(graph)}, describe_graph(graph))


def _start(graph: Graph, run_dir: Path, duration_s: float | None, probe: bool):
    # Imported here: `graph` must work without a ROS graph, and probing needs rclpy.
    from ssm_vla_policy.launcher import supervisor_for

    try:
        supervisor = supervisor_for(graph, run_dir, echo=sys.stderr)
    except LookupError as exc:
        raise CliError(str(exc)) from None
    print(describe_graph(graph), file=sys.stderr)
    print(f"logs: {supervisor.log_dir}", file=sys.stderr)
    graph_probe = None
    if probe:
        from ssm_vla_policy.graph_probe import GraphProbe

        graph_probe = GraphProbe()
    started = time.monotonic()
    try:
        result = supervisor.run(duration_s)
        snapshot = graph_probe.snapshot() if graph_probe else None
    finally:
        if graph_probe:
            graph_probe.close()
    return result, snapshot, time.monotonic() - started, supervisor.log_dir


def _run_dir(args: argparse.Namespace) -> Path:
    if args.run_dir:
        return Path(args.run_dir)
    return Path(tempfile.mkdtemp(prefix="ssm-vla-run-"))


def _launch_handler(args: argparse.Namespace) -> CommandResult:
    graph = build_graph(_options(args))
    result, _, elapsed, log_dir = _start(graph, _run_dir(args), args.duration, probe=False)
    data = {"ok": result.ok, "stopped_by": result.reason, "elapsed_s": round(elapsed, 2),
            "returncodes": result.returncodes, "logs": str(log_dir)}
    if not result.ok:
        data["error"] = result.exits[0].describe().splitlines()[0]
        for exit_ in result.exits:
            print(exit_.describe(), file=sys.stderr)
    text = f"graph stopped ({result.reason}) after {elapsed:.1f} s; exit codes: {result.returncodes}"
    return CommandResult(data, text, exit_code=0 if result.ok else 1)


def _demo_handler(args: argparse.Namespace) -> CommandResult:
    graph = build_graph(GraphOptions(profile="sim"))
    result, snapshot, elapsed, log_dir = _start(graph, _run_dir(args), args.duration, probe=True)
    expected = [spec.name for spec in graph.nodes]
    missing = [name for name in expected if name not in snapshot.nodes_seen_after_s]
    ok = result.ok and not missing
    data = {
        "ok": ok,
        "profile": graph.profile,
        "elapsed_s": round(elapsed, 2),
        "nodes_seen_after_s": {n: snapshot.nodes_seen_after_s.get(n) for n in expected},
        "missing_nodes": missing,
        "topics": snapshot.topics,
        "diagnostics": snapshot.diagnostics,
        "returncodes": result.returncodes,
        "logs": str(log_dir),
    }
    lines = [f"demo: started the '{graph.profile}' graph for {elapsed:.1f} s"]
    for name in expected:
        up = snapshot.nodes_seen_after_s.get(name)
        lines.append(f"  node {name:<18} " + (f"seen after {up:.2f} s" if up is not None else "NEVER SEEN"))
    lines.append(f"  {len(snapshot.topics)} topics:")
    lines += [f"    {topic:<40} {', '.join(types)}" for topic, types in snapshot.topics.items()]
    lines.append("  diagnostics:")
    lines += [f"    {d['level']:<5} {name}: {d['message']}" for name, d in snapshot.diagnostics.items()]
    lines.append(f"  exit codes after stop: {result.returncodes}")
    if not ok:
        reason = result.exits[0].describe() if result.exits else f"nodes never seen: {', '.join(missing)}"
        data["error"] = reason.splitlines()[0]
        print(reason, file=sys.stderr)
    return CommandResult(data, "\n".join(lines), exit_code=0 if ok else 1)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    graph = subparsers.add_parser("graph", parents=[common], help="print the node graph a profile starts",
                                  description="Print nodes, parameters and remappings of a graph profile.")
    _add_graph_options(graph)
    graph.set_defaults(handler=_graph_handler)

    launch = subparsers.add_parser(
        "launch", parents=[common], help="start a node graph as supervised processes (Ctrl-C stops it)",
        description="Start a node graph as supervised processes: the pip venv's `ros2 launch`. "
        "A node that dies is reported with its exit code and last log lines, and the graph is stopped.",
    )
    _add_graph_options(launch)
    launch.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    launch.add_argument("--run-dir", default="", help="where parameters and per-node logs go (default: a temp dir)")
    launch.set_defaults(handler=_launch_handler)

    demo = subparsers.add_parser(
        "demo", parents=[common], help="start the sim graph, report what came up, stop",
        description="Start the simulation graph, watch it from inside ROS (nodes, topics, diagnostics), stop cleanly.",
    )
    demo.add_argument("--duration", type=float, default=8.0, help="seconds to run the graph (default: 8)")
    demo.add_argument("--run-dir", default="", help="where parameters and per-node logs go (default: a temp dir)")
    demo.set_defaults(handler=_demo_handler)
