"""`ssm-vla collect`: scripted demonstrations in the sim, recorded through the whole graph, one bag each."""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

from ssm_vla.action_space import ACTION_SPACES, DEFAULT_ACTION_SPACE
from ssm_vla.cli.output import CliError, CommandResult, require_simulator
from ssm_vla_policy.domains import claim_domain_id
from ssm_vla_policy.graph import GraphOptions, build_graph
from ssm_vla_policy.resumable import ResumableRun, SettingsMismatch

EXPERT_PERIOD_S = 0.1  # the expert answers every camera frame (10 Hz), like a 10 Hz policy


def plan(tasks: list[str], episodes: int, variant: str, seed: int) -> list:
    """Every episode to collect: `episodes` of each task, seeds seed, seed+1, ... in order."""
    from ssm_vla.tasks.planning import plan_episode
    from ssm_vla.tasks.suite import load_suite

    from ssm_vla.tasks.planning import PlannedEpisode

    suite = load_suite()
    planned = []
    for _ in range(episodes):
        for task in tasks:
            s = seed + len(planned)
            try:
                spec = plan_episode(suite, [task], s, variant)
            except (KeyError, ValueError) as exc:
                raise CliError(str(exc.args[0]) if exc.args else str(exc)) from None
            planned.append(PlannedEpisode(spec.tasks, s, variant, spec.instructions))
    return planned


RUN_FILE = "collect_run.json"  # the settings the episodes in EPISODES_FILE were collected with
EPISODES_FILE = "episodes.jsonl"  # one finished episode per line, appended as they finish: --resume goes on there


def _settings(args: argparse.Namespace, tasks: list[str]) -> dict:
    """Everything the planned episodes and their recording depend on; a resumed run must match it. Not the number of
    episodes: the plan for more episodes per task starts with the plan for fewer, so a rerun may add episodes."""
    return {"tasks": list(tasks), "variant": args.variant, "seed": args.seed,
            "action_space": args.action_space, "time_limit_s": args.time_limit, "camera_size": args.camera_size}


def _record(outcome) -> dict:
    from ssm_vla.provenance import code_revision

    return {"bag": outcome.bag, "tasks": list(outcome.episode.tasks), "seed": outcome.episode.seed,
            "success": outcome.success, "reason": outcome.reason, "messages": outcome.messages,
            "sim_s": round(outcome.sim_s, 2), "code": code_revision()}


def _all_tasks() -> list[str]:
    from ssm_vla.tasks.suite import load_suite

    return list(load_suite().tasks)


def _handler(args: argparse.Namespace) -> CommandResult:
    require_simulator("collect")
    if bool(args.task) == bool(args.all):
        raise CliError("say which tasks: --task NAME (repeatable) or --all", exit_code=2)
    if args.episodes < 1:
        raise CliError("--episodes must be at least 1", exit_code=2)
    if args.camera_size < 0:
        raise CliError("--camera-size must be >= 0 (0 = camera_ingest's default)", exit_code=2)
    if not args.time_limit > 0:
        raise CliError("--time-limit must be positive", exit_code=2)
    tasks = _all_tasks() if args.all else args.task
    planned = plan(tasks, args.episodes, args.variant, args.seed)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.resume:
        raise CliError(f"{out} is not empty: collect into a new directory (bags are never overwritten), or pass "
                       "--resume to go on with the run there", exit_code=2)
    if args.resume and out.exists() and any(out.iterdir()) and not (out / RUN_FILE).exists():
        # Bags from a run that kept no journal: resuming would record every episode again beside them.
        raise CliError(f"{out} holds no resumable collection (no {RUN_FILE}): collect into a new directory",
                       exit_code=2)
    try:
        journal = ResumableRun(out, _settings(args, tasks), RUN_FILE, EPISODES_FILE, "a collection")
    except SettingsMismatch as exc:
        raise CliError(str(exc), exit_code=2) from None
    previous = journal.finished()
    done = {(r["seed"], tuple(r["tasks"])) for r in previous}
    # An episode under way when a run was stopped has its bag (closed as failed, or cut short by a kill) but no
    # line: it is recorded again, and the old bag stays where it is, marked.
    episodes = [e for e in planned if (e.seed, e.tasks) not in done]
    if not episodes:  # every planned episode is journalled: nothing to record, no graph to start
        return _summary(args, out, previous, planned, [], 0.0, {"note": "nothing left to record"}, logs="",
                        domain=None)
    # A domain of its own: another collection or evaluation on the same domain would exchange clocks, joint states
    # and chunks with this graph, and its bags would record both.
    domain = claim_domain_id(avoid=(int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),))
    options = GraphOptions(profile="sim", timing_mode="lockstep", record=True, bag_dir=str(out.resolve()),
                           expert_policy=True, action_space=args.action_space, scene_variant=args.variant,
                           camera_size=args.camera_size, robot_model=False)
    graph = build_graph(options)

    from tqdm import tqdm

    from ssm_vla_policy.collection import CollectionError, CollectLimits, Collector, collect
    from ssm_vla_policy.launcher import supervisor_for

    supervisor = supervisor_for(graph, out / "run", echo=sys.stderr if args.verbose else None, domain_id=domain)
    stop = threading.Event()
    result: dict = {}
    outcomes = []
    started = time.monotonic()

    def operate() -> None:
        limits = CollectLimits(sim_s_per_task=args.time_limit)
        collector = Collector("scripted_expert", args.action_space, EXPERT_PERIOD_S, limits, stop=stop,
                              domain_id=domain)
        bar = tqdm(total=len(planned), initial=len(previous), unit="episode", desc="collect", file=sys.stderr,
                   disable=args.json)
        try:
            collector.wait_until_ready()

            def progress(outcome) -> None:
                outcomes.append(outcome)
                journal.add(_record(outcome))
                bar.update(1)
                bar.set_postfix(success=f"{sum(o.success for o in outcomes) / len(outcomes):.2f}",
                                last=outcome.episode.tasks[0])
                if not outcome.success:
                    tqdm.write(f"episode {len(outcomes) - 1} ({', '.join(outcome.episode.tasks)}, seed "
                               f"{outcome.episode.seed}) failed: {outcome.reason}; kept as {outcome.bag}",
                               file=sys.stderr)

            collect(episodes, collector, progress)
        except CollectionError as exc:
            result["error"] = str(exc)
        except KeyboardInterrupt:
            result["error"] = "interrupted"
        finally:
            bar.close()
            collector.close()
            supervisor.request_stop()

    worker = threading.Thread(target=operate, name="collect", daemon=True)
    try:
        supervisor.start()
    except LookupError as exc:
        raise CliError(str(exc)) from None
    worker.start()
    run = supervisor.run()
    stop.set()
    worker.join(30)
    elapsed = time.monotonic() - started
    if not run.ok and "error" not in result:
        result["error"] = run.exits[0].describe().splitlines()[0]
    return _summary(args, out, previous, planned, outcomes, elapsed, result, logs=str(supervisor.log_dir),
                    domain=domain)


def _summary(args: argparse.Namespace, out: Path, previous: list[dict], planned: list, outcomes: list,
             elapsed: float, result: dict, logs: str, domain: int | None) -> CommandResult:
    """collect.json and the closing lines, over the journalled episodes and this run's; `domain`: the graph's ROS
    domain (None: no graph was started)."""
    from ssm_vla.provenance import revisions_of

    records = previous + [_record(o) for o in outcomes]
    per_task: dict[str, dict] = {}
    for r in records:
        t = per_task.setdefault(" -> ".join(r["tasks"]), {"episodes": 0, "successes": 0})
        t["episodes"] += 1
        t["successes"] += r["success"]
    successes = sum(r["success"] for r in records)
    sim_s = sum(o.sim_s for o in outcomes)  # this run's, for its real-time factor
    summary = {
        "ok": "error" not in result and len(records) == len(planned),
        "out": str(out), "episodes": len(records), "planned": len(planned), "resumed_episodes": len(previous),
        "successes": successes,
        "success_rate": round(successes / len(records), 4) if records else 0.0,
        "per_task": per_task, "sim_s": round(sim_s, 2), "wall_s": round(elapsed, 2),
        "real_time_factor": round(sim_s / elapsed, 3) if elapsed else 0.0,
        "action_space": args.action_space, "variant": args.variant,
        "bags": records,
        "code_revisions": revisions_of(records),  # a resumed run may span several
        "logs": logs,
        "ros_domain": domain,  # the graph's own (ROS_DOMAIN_ID=N to watch it)
        **result,
    }
    (out / "collect.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    lines = [f"collected {len(records)}/{len(planned)} episodes into {out}"
             + (f" ({len(previous)} from before)" if previous else "")
             + f": success rate {summary['success_rate']:.2f}, {sim_s:.0f} s of sim time in {elapsed:.0f} s"]
    lines += [f"  {task:<32} {t['successes']}/{t['episodes']}" for task, t in per_task.items()]
    if "error" in result:
        lines.append(f"stopped early: {result['error']} (logs: {logs})")
    return CommandResult(summary, "\n".join(lines), exit_code=0 if summary["ok"] else 1)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    parser = subparsers.add_parser(
        "collect", parents=[common], help="record scripted demonstrations in the sim, one bag per episode",
        description="Run the sim graph in lock-step (bridge with its scripted expert as the policy, camera ingest, "
                    "executor, recorder) and record one bag per episode. Failed episodes are kept and marked.")
    parser.add_argument("--task", action="append", default=[], help="task to collect (repeatable)")
    parser.add_argument("--all", action="store_true", help="every task of the suite")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per task (default 1)")
    parser.add_argument("--variant", default="A", help="scene variant (A, B, C: training; D: test)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode; the next ones count up")
    parser.add_argument("--action-space", default=DEFAULT_ACTION_SPACE, choices=sorted(ACTION_SPACES))
    parser.add_argument("--time-limit", type=float, default=30.0,
                        help="sim seconds per task before an episode counts as failed (default 30)")
    parser.add_argument("--camera-size", type=int, default=0, metavar="PX",
                        help="side of the square frames recorded (camera_ingest's output; 0 = its default, 224; "
                             "the sim renders 128)")
    parser.add_argument("--out", required=True, help="new directory for the bags and collect.json")
    parser.add_argument("--resume", action="store_true",
                        help="go on with the run in --out (same settings): the episodes it finished are kept")
    parser.add_argument("--verbose", action="store_true", help="echo the nodes' logs to stderr")
    parser.set_defaults(handler=_handler)
