"""`ssm-vla eval`: closed-loop success of a policy in the sim, CALVIN style, on the real node graph."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

from ssm_vla.cli.output import CliError, CommandResult, require_simulator
from ssm_vla_policy.eval_results import CHAINS_FILE, RUN_FILE, SUMMARY_FILE
from ssm_vla_policy.graph import GraphOptions, build_graph
from ssm_vla_policy.resumable import ResumableRun, SettingsMismatch, append_jsonl, read_jsonl

DEFAULT_SEED = 100_000  # far from every collection seed (A: 0.., B: 1000.., C: 2000..): no start seen in training


def policy_for_graph(name_or_path: str) -> tuple[Path, int]:
    """(the policy's checkpoint directory, the frame size camera_ingest must publish for it), or a CliError
    (exit 2) naming the checkpoint and the problem."""
    from ssm_vla.vla.config import VlaError
    from ssm_vla.vla.policy import read_deployment_spec
    from ssm_vla.vla.pretrained import resolve_policy

    try:
        checkpoint = resolve_policy(name_or_path).resolve()
        spec = read_deployment_spec(checkpoint)
    except VlaError as exc:
        raise CliError(str(exc), exit_code=2) from None
    return checkpoint, spec.camera_size[spec.cameras[0]][0]  # what the policy was trained on


def _instructions(path: str | None) -> dict[str, list[str]] | None:
    if not path:
        return None
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CliError(f"{path}: cannot read instructions: {exc}", exit_code=2) from None
    if not isinstance(data, dict) or not all(isinstance(v, list) and v and all(isinstance(s, str) and s.strip()
                                                                               for s in v) for v in data.values()):
        raise CliError(f"{path}: expected a mapping task_name: [instruction, ...] with non-empty lists of text",
                       exit_code=2)
    return {str(k): [s.strip() for s in v] for k, v in data.items()}


FIGURES_FILE = "figures.jsonl"  # the latency and holds of each run that added chains (one line per run)
ROLLOUTS_FILE = "rollouts.jsonl"  # in the report directory: the GIFs written so far, one line each


def _run_identity(args: argparse.Namespace) -> dict:
    """Everything a chain's outcome depends on besides its seed and tasks; a resumed run must match it."""
    return {"policy": args.policy, "checkpoint": args.checkpoint_path, "variant": args.variant,
            "timing": args.timing, "latency_s": args.latency, "replan_every": args.replan_every,
            "flow_noise": args.flow_noise,
            "time_limit_s": args.time_limit, "instructions": _instructions(args.instructions),
            # only when asked for: runs made before the option existed used the executor's default and resume as such
            **({"aggregation": args.aggregation} if args.aggregation else {}),
            **({"tool_orientation": args.tool_orientation} if args.tool_orientation else {})}


def _executor_default(name: str):
    from ssm_vla_policy.execution.executor_core import ExecutorConfig  # pinocchio and ruckig: only when running

    return getattr(ExecutorConfig, name)


def _check_executor_choices(args: argparse.Namespace) -> None:
    """--aggregation and --tool-orientation: empty (the executor's default) or one of its values."""
    from ssm_vla_policy.execution.aggregation import AGGREGATION_MODES  # pinocchio and ruckig: only when running
    from ssm_vla_policy.execution.chunks import TOOL_ORIENTATIONS

    for option, text, choices in (("--aggregation", args.aggregation, AGGREGATION_MODES),
                                  ("--tool-orientation", args.tool_orientation, TOOL_ORIENTATIONS)):
        if text and text not in choices:
            raise CliError(f"{option} must be one of {', '.join(choices)}, got {text!r}", exit_code=2)


def _chain_record(chain) -> dict:
    return {"seed": chain.seed, "tasks": list(chain.tasks), "completed": chain.completed, "wall_s": chain.wall_s,
            "subtasks": [vars(s) for s in chain.subtasks]}


def _code_revisions(journal: ResumableRun | None, ran_any: bool) -> list[str]:
    """Every code revision that ran chains of this result: a resumed run may span commits. The journal holds this
    run's chains too; without one, only this run's revision."""
    from ssm_vla.provenance import code_revision, revisions_of

    if journal is not None:
        return revisions_of(journal.finished())
    return [code_revision()] if ran_any else []


def _resume(out: Path, identity: dict) -> tuple[ResumableRun, dict]:
    """The run in `out`, and the chains it has done with the same identity, keyed by (seed, tasks)."""
    from ssm_vla_policy.eval_results import chain_from_record

    try:
        run = ResumableRun(out, identity, RUN_FILE, CHAINS_FILE, "an evaluation run")
    except SettingsMismatch as exc:
        raise CliError(str(exc), exit_code=2) from None
    done = {}
    for record in run.finished():
        try:
            chain = chain_from_record(record)
        except (ValueError, KeyError, TypeError):
            continue  # not a chain record: that chain runs again
        done[(chain.seed, chain.tasks)] = chain
    return run, done


def _graph_options(args: argparse.Namespace, camera_size: int) -> GraphOptions:
    expert = args.policy == "expert"
    return GraphOptions(profile="sim", timing_mode=args.timing, scene_variant=args.variant,
                        publish_visual_cot=bool(args.report) and not expert,
                        instruction_from_episode=True,  # --instructions travel with the episode too
                        expert_policy=expert, checkpoint="" if expert else args.checkpoint_path,
                        device=args.device, camera_size=camera_size, policy_latency_s=args.latency,
                        replan_every=args.replan_every, policy_threads=args.threads, flow_noise=args.flow_noise,
                        aggregation=args.aggregation, tool_orientation=args.tool_orientation, robot_model=False)


def _handler(args: argparse.Namespace) -> CommandResult:
    require_simulator("eval")
    from ssm_vla_policy.evaluation import EvalLimits, plan_chains

    if args.chains < 1 or args.chain_length < 1 or args.workers < 1:
        raise CliError("--chains, --chain-length and --workers must be at least 1", exit_code=2)
    _check_executor_choices(args)
    args.checkpoint_path = ""
    if args.policy == "model":
        checkpoint, camera_size = policy_for_graph(args.checkpoint)
        args.checkpoint_path = str(checkpoint)
    else:
        camera_size = args.camera_size
    # the checkpoint first: planning imports the sim (pybullet says hello on stderr)
    tasks = [t for t in (args.tasks or "").split(",") if t]
    try:
        chains = plan_chains(args.chains, args.chain_length, args.variant, args.seed, tasks,
                             _instructions(args.instructions))
    except (KeyError, ValueError) as exc:
        raise CliError(str(exc.args[0]) if exc.args else str(exc), exit_code=2) from None
    out = Path(args.out) if args.out else None
    journal, previous = _resume(out, _run_identity(args)) if out is not None else (None, {})
    todo = [c for c in chains if (c.seed, c.tasks) not in previous]
    graph = build_graph(_graph_options(args, camera_size))

    from tqdm import tqdm

    from ssm_vla.provenance import code_revision
    from ssm_vla_policy.eval_results import summary
    from ssm_vla_policy.evaluation import RunFigures, merge_figures, run_chains_in_parallel

    run_dir = Path(tempfile.mkdtemp(prefix="ssm-vla-eval-")) if out is None else out / "run"
    started = time.monotonic()
    report_dir = Path(args.report) if args.report else None
    # A resumed run reports the GIFs and the latency of every run that added chains to `out`, not just its own.
    rollouts: list[dict] = read_jsonl(report_dir / ROLLOUTS_FILE) if report_dir is not None and previous else []
    kept: dict[tuple[str, bool], int] = {}
    for r in rollouts:
        kept[(r["task"], r["success"])] = kept.get((r["task"], r["success"]), 0) + 1

    def keep_rollout(chain, sub, frames) -> None:
        """Every failure up to --report-failures per task, and the first success of each task, as a GIF."""
        limit = args.report_failures if not sub.success else 1
        if report_dir is None or not frames or kept.get((sub.task, sub.success), 0) >= limit:
            return
        kept[(sub.task, sub.success)] = kept.get((sub.task, sub.success), 0) + 1
        from ssm_vla_policy.eval_report import write_rollout_gif

        name = f"rollouts/{sub.task}_seed{chain.seed}_{'ok' if sub.success else 'fail'}.gif"
        write_rollout_gif(frames, sub.instruction, sub.success, report_dir / name)
        rollouts.append({"gif": name, "task": sub.task, "seed": chain.seed, "success": sub.success,
                         "sim_s": sub.sim_s, "instruction": sub.instruction})
        append_jsonl(report_dir / ROLLOUTS_FILE, rollouts[-1])

    done = [previous[(c.seed, c.tasks)] for c in chains if (c.seed, c.tasks) in previous]
    bar = tqdm(total=len(chains), initial=len(done), unit="chain", desc="eval", file=sys.stderr, disable=args.json)

    def finished(result) -> None:
        done.append(result)
        if out is not None:
            journal.add({**_chain_record(result), "code": code_revision()})
        bar.update(1)
        bar.set_postfix(avg_len=f"{sum(c.completed for c in done) / len(done):.2f}")

    runs = []  # every planned chain already in `out`: nothing to run, no graph to start
    try:
        if todo:
            runs = run_chains_in_parallel(graph, todo, run_dir, args.workers,
                                          limits=EvalLimits(sim_s_per_subtask=args.time_limit),
                                          policy=args.policy == "model", capture=report_dir is not None,
                                          on_chain=finished, on_subtask=keep_rollout,
                                          echo=sys.stderr if args.verbose else None,
                                          trace_dir=Path(args.trace) if args.trace else None)
    except LookupError as exc:
        raise CliError(str(exc)) from None
    finally:
        bar.close()
    order = {(c.seed, c.tasks): i for i, c in enumerate(chains)}
    done.sort(key=lambda c: order[(c.seed, c.tasks)])  # workers finish out of order; report in plan order
    errors = [r.error for r in runs if r.error]
    state = {"error": errors[0]} if errors else {}
    figures = merge_figures([r.figures for r in runs])
    if out is not None:
        if todo:
            append_jsonl(out / FIGURES_FILE, dataclasses.asdict(figures))
        figures = merge_figures([RunFigures(**f) for f in read_jsonl(out / FIGURES_FILE)])
    report = {
        "ok": "error" not in state and len(done) == len(chains),
        **summary(done, args.chain_length),
        "planned": len(chains), "variant": args.variant, "seed": args.seed,
        "policy": args.policy, "checkpoint": args.checkpoint_path or None,
        "timing": args.timing, "policy_latency_s": args.latency if args.policy == "model" else None,
        "replan_every": args.replan_every, "flow_noise": args.flow_noise,
        "aggregation": args.aggregation or _executor_default("aggregation"),
        "tool_orientation": args.tool_orientation or _executor_default("tool_orientation"),
        "time_limit_s": args.time_limit,
        **(figures.latency() if figures else {}),
        "late_chunk_holds": figures.late_chunk_holds if figures else None,
        "executor_holds": figures.holds if figures else None,
        "wall_s": round(time.monotonic() - started, 1),
        "resumed_chains": len(previous),
        "code_revisions": _code_revisions(journal, bool(todo)),
        "chain_results": [_chain_record(c) for c in done],
        "logs": str(runs[0].log_dir) if runs else "",
        "ros_domains": [r.domain_id for r in runs],  # one per graph, each its own (ROS_DOMAIN_ID=N to watch one)
        **{k: v for k, v in state.items() if k == "error"},
    }
    lines = [f"{len(done)}/{len(chains)} chains on variant {args.variant} (seeds {args.seed}..{args.seed + len(chains) - 1}"
             f", {args.policy}{': ' + args.checkpoint_path if args.checkpoint_path else ''}): average length "
             f"{report['avg_len']:.2f} of {args.chain_length}",
             "  success after 1..k: " + ", ".join(f"{r:.2f}" for r in report["success_after"])]
    lines += [f"  {task:<28} {t['successes']}/{t['episodes']} ({t['success']:.2f})"
              for task, t in report["per_task"].items()]
    if report["estopped_subtasks"]:
        lines.append(f"  {report['estopped_subtasks']} subtask(s) ended with the executor's e-stop latched (the arm "
                     "frozen; released before the next chain): see each subtask's `estop` in eval.json")
    if report["stalled_subtasks"]:
        lines.append(f"  {report['stalled_subtasks']} subtask(s) failed because the graph stopped answering (stalled: "
                     "sim time stuck; see the node logs)")
    if figures and figures.chunk_latency_ms:
        lines.append(f"  policy latency (observation -> chunk) p50 {report['latency_p50_ms']:.1f} ms, p99 "
                     f"{report['latency_p99_ms']:.1f} ms over {report['chunks']} chunks; executor holds for a late "
                     f"chunk: {report['late_chunk_holds']}")
    if out is not None:
        lines.append(f"  results: {out / SUMMARY_FILE}")
    if report_dir is not None:
        from ssm_vla_policy.eval_report import write_html, write_task_bars

        report_dir.mkdir(parents=True, exist_ok=True)
        bars = write_task_bars(report["per_task"], report_dir / "per_task.png",
                               f"{args.policy} on variant {args.variant}: success per task")
        page = write_html(report, bars, rollouts, report_dir / "index.html")
        report["report"] = str(page)
        lines.append(f"  report: {page} ({len(rollouts)} rollout GIFs)")
    if "error" in state:
        lines.append(f"stopped early: {state['error']} (logs: {report['logs']})")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / SUMMARY_FILE).write_text(json.dumps(report, indent=1), encoding="utf-8")
    return CommandResult(report, "\n".join(lines), exit_code=0 if report["ok"] else 1)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    from ssm_vla.vla.pretrained import DEFAULT_POLICY

    parser = subparsers.add_parser(
        "eval", parents=[common], help="closed-loop success of a policy in the sim (CALVIN-style chains)",
        description="Run the sim graph (bridge, camera ingest, executor, policy node) in lock-step and score the "
                    "policy on chains of tasks: success after 1..k tasks in a row, average chain length, per-task "
                    "success. --chain-length 1 --tasks T,... gives single-task rates (--chains episodes of each).")
    parser.add_argument("--checkpoint", default=DEFAULT_POLICY,
                        help=f"VLA run/checkpoint directory or bundled policy name (default {DEFAULT_POLICY})")
    parser.add_argument("--policy", choices=["model", "expert"], default="model",
                        help="'expert': the bridge's scripted expert through the same harness (its own check)")
    parser.add_argument("--variant", default="D", help="scene variant (default D, the unseen one)")
    parser.add_argument("--chains", type=int, default=10, help="chains (or, with --tasks, episodes per task)")
    parser.add_argument("--chain-length", type=int, default=5)
    parser.add_argument("--tasks", help="comma-separated tasks, with --chain-length 1")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"seed of the first chain (default "
                                                                      f"{DEFAULT_SEED}); the next ones count up")
    parser.add_argument("--instructions", help="YAML task_name: [instruction, ...] replacing the suite's phrasings")
    parser.add_argument("--time-limit", type=float, default=20.0,
                        help="sim seconds per subtask before it fails (default 20: the expert needs at most 9.3 in "
                             "chains, 6.1 alone)")
    parser.add_argument("--timing", choices=["lockstep", "realtime"], default="lockstep",
                        help="lockstep (default: the sim waits; results do not depend on the machine) or realtime")
    parser.add_argument("--latency", type=float, default=GraphOptions.policy_latency_s,
                        help=f"lock-step: sim seconds one inference costs (default {GraphOptions.policy_latency_s})")
    parser.add_argument("--replan-every", type=int, default=0, help="observations between inferences (0: the "
                                                                    "checkpoint's default)")
    parser.add_argument("--flow-noise", choices=["sampled", "zero"], default=GraphOptions.flow_noise,
                        help="the flow head's starting noise (policy_node's flow_noise)")
    parser.add_argument("--aggregation", default="",
                        help="how the executor combines overlapping chunks (its `aggregation` parameter; default: "
                             "the executor's, replace): replace, temporal_ensemble (ACT's, usually with "
                             "--replan-every 1) or first_k")
    parser.add_argument("--tool-orientation", default="",
                        help="the executor's `tool_orientation`: free (its default: each row's orientation) or "
                             "top_down (the tool kept pointing down, each row's heading kept)")
    parser.add_argument("--workers", type=int, default=1,
                        help="graphs run side by side, each on its own ROS domain (for bigger machines; the same "
                             "results as one)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0, help="torch threads of the policy (0: torch's default)")
    parser.add_argument("--camera-size", type=int, default=128, help="expert only: frame size camera_ingest publishes")
    parser.add_argument("--out", help="directory for eval.json, chains.jsonl (finished chains: a rerun with the same "
                                      "--out goes on from them) and the graph's logs")
    parser.add_argument("--report", metavar="DIR", help="write an HTML report: summary, per-task bars, and GIFs of "
                                                         "failed subtasks (and each task's first success)")
    parser.add_argument("--report-failures", type=int, default=3, help="GIFs of failures kept per task (default 3)")
    parser.add_argument("--trace", metavar="DIR",
                        help="write a digest of every observation and chunk of each chain to DIR/seed_<seed>.jsonl, "
                             "to find where two runs of one chain part (tools/experiments/trace_diff.py)")
    parser.add_argument("--verbose", action="store_true", help="echo the nodes' logs to stderr")
    parser.set_defaults(handler=_handler)
