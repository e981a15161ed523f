"""`ssm-vla faults`: inject faults into the running sim graph and check what the stack promises about them."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from ssm_vla.cli.output import CliError, CommandResult, require_simulator


def _selected(args: argparse.Namespace):
    from ssm_vla_policy.faults.scenarios import SCENARIOS, scenario

    if args.all:
        return list(SCENARIOS)
    if args.quick:
        return [s for s in SCENARIOS if s.quick]
    if not args.scenario:
        raise CliError("say which faults: --scenario NAME[,NAME...], --quick or --all (--list shows them)", 2)
    try:
        return [scenario(n.strip()) for n in ",".join(args.scenario).split(",") if n.strip()]
    except KeyError as exc:
        raise CliError(str(exc.args[0]), 2) from None


def _listing() -> CommandResult:
    from ssm_vla_policy.faults.scenarios import SCENARIOS

    rows = {s.name: {"fault": s.fault, "policy": s.policy, "quick": s.quick, "promise": s.promise} for s in SCENARIOS}
    text = "\n".join(f"{s.name:28s} {'quick ' if s.quick else '      '}{s.promise}" for s in SCENARIOS)
    return CommandResult({"scenarios": rows}, text)


def _handler(args: argparse.Namespace) -> CommandResult:
    if args.list:
        return _listing()
    if args.fuzz:
        return _fuzz(args)
    require_simulator("faults")
    if args.soak:
        return _soak(args)
    from ssm_vla_policy.cli.eval_command import policy_for_graph
    from ssm_vla_policy.faults.report import write_report
    from ssm_vla_policy.faults.runner import run_scenario

    chosen = _selected(args)
    model = args.policy != "expert"
    checkpoint, camera_size = policy_for_graph(args.policy if model else args.checkpoint)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ssm-vla-faults-"))
    results, started = {}, time.monotonic()
    for i, chosen_scenario in enumerate(chosen, 1):
        run = chosen_scenario if not model else _with_model(chosen_scenario)
        print(f"[{i}/{len(chosen)}] {run.name}: {run.fault} ...", file=sys.stderr, flush=True)
        result = run_scenario(run, out / run.name, str(checkpoint), camera_size, echo=sys.stderr if args.verbose
                              else None)
        results[run.name] = result
        print(f"    {result.verdict}: {result.observed}", file=sys.stderr, flush=True)
    report = {"ok": all(r.passed for r in results.values()),
              "scenarios": {name: r.as_json() for name, r in results.items()},
              "passed": sum(r.passed for r in results.values()), "total": len(results),
              "inconclusive": sum(bool(r.inconclusive) for r in results.values()),
              "policy": "expert" if not model else str(checkpoint), "checkpoint_for_policy_faults": str(checkpoint),
              "wall_s": round(time.monotonic() - started, 1), "logs": str(out)}
    (out / "faults.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    if args.report:
        report["report"] = str(write_report(Path(args.report), results, out))
    lines = [f"{r.verdict:12s}  {name:28s} {r.observed}" for name, r in results.items()]
    lines.append(f"{report['passed']}/{report['total']} scenarios passed ({report['inconclusive']} inconclusive) in "
                 f"{report['wall_s']:.0f} s; logs in {out}"
                 + (f"; report {report['report']}" if args.report else ""))
    return CommandResult(report, "\n".join(lines), exit_code=0 if report["ok"] else 1)


def _soak(args: argparse.Namespace) -> CommandResult:
    from ssm_vla_policy.faults.soak import run_soak

    if args.soak <= 0:
        raise CliError(f"--soak takes the minutes to run, > 0; got {args.soak}", 2)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ssm-vla-soak-"))
    report = run_soak(args.soak, out, args.seed, echo=sys.stderr if args.verbose else None,
                      progress=lambda text: print(text, file=sys.stderr, flush=True))
    growth = ", ".join(f"{n} {r['rss_growth_mb_per_hour_second_half']:+.0f}" for n, r in report["resources"].items()
                       if r["rss_growth_mb_per_hour_second_half"] is not None)
    text = (f"{'PASS' if report['ok'] else 'FAIL'}: {report['minutes']:.0f} min, {report['episodes']} episodes "
            f"({report['tasks_done']} tasks done), {report['faults_total']} faults, {report['limit_violations']} limit "
            f"violations, {report['executor_holds']} holds; RSS growth (MB/h, second half): {growth}; "
            f"plot {report['plot']}; {out / 'soak.json'}")
    return CommandResult(report, text, exit_code=0 if report["ok"] else 1)


def _fuzz(args: argparse.Namespace) -> CommandResult:
    """Corrupted messages through the nodes' validation and broken bags through `dataset build`: a table of
    accepted / refused / defects per target and corruption class (no graph, no simulator)."""
    from ssm_vla_policy.faults import fuzz_bags, fuzz_messages
    from ssm_vla_policy.faults.fuzz_targets import targets

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    started = time.monotonic()
    combos = 50 if args.cases is None else args.cases
    messages = fuzz_messages.sweep(targets(), args.seed, combos, progress=say)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="ssm-vla-fuzz-"))
    valid = fuzz_bags.write_small_episode(out / "valid_bag")
    cases = fuzz_bags.bag_cases(valid, args.seed, flips=max(1, combos // 5), truncations=max(4, combos))
    say(f"bags: {len(cases)} cases")
    bags = fuzz_bags.sweep_bags(valid, out, cases, progress=say)
    rows = {**{f"{t}": r for t, r in fuzz_messages.table(messages).items()},
            "dataset_build": fuzz_bags.bag_table(bags)}
    outcomes = ("accepted", "refused", "unnamed", "bad_output", "crashed", "slow", "unrepresentable")
    defects = sum(r.get(o, 0) for by_kind in rows.values() for r in by_kind.values() for o in fuzz_messages.DEFECTS)
    report = {"ok": defects == 0, "seed": args.seed, "cases": len(messages) + len(bags), "defects": defects,
              "wall_s": round(time.monotonic() - started, 1), "table": rows, "bags_in": str(out)}
    lines = [f"{'target':26s} {'corruption class':44s} " + " ".join(f"{o[:6]:>6s}" for o in outcomes)
             + "  first refusal (or defect)"]
    for target, by_kind in rows.items():
        for kind, row in by_kind.items():
            example = row["defect"] or row["example"]
            lines.append(f"{target:26s} {kind[:44]:44s} " + " ".join(f"{row.get(o, 0):6d}" for o in outcomes)
                         + f"  {example[:140]}")
    lines.append(f"{report['cases']} cases, {defects} defects (unnamed, bad_output, crashed, slow) in "
                 f"{report['wall_s']:.0f} s (seed {args.seed})")
    return CommandResult(report, "\n".join(lines), exit_code=0 if report["ok"] else 1)


def _with_model(scenario):
    """A scenario run with the learned policy: the task's success is the policy's business, not the fault's, so
    recovery means that the arm moves again after the fault."""
    import dataclasses

    expect = scenario.expect
    if expect.episode_succeeds:
        expect = dataclasses.replace(expect, episode_succeeds=False, moves_again_within_s=3.0)
    return dataclasses.replace(scenario, policy="model", expect=expect)


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    from ssm_vla.vla.pretrained import DEFAULT_POLICY

    parser = subparsers.add_parser(
        "faults", parents=[common], help="fault injection over the running sim graph (cameras, joint states, "
                                         "chunks, processes)",
        description="Start the sim graph per scenario, inject the fault while the arm moves, and check the "
                    "command stream against the limits, the hold, the recovery and the diagnostics "
                    "(docs/RELIABILITY.md).")
    parser.add_argument("--scenario", action="append", help="scenario name(s), comma-separated; --list shows them")
    parser.add_argument("--all", action="store_true", help="every scenario")
    parser.add_argument("--quick", action="store_true", help="the quick subset `make test` runs")
    parser.add_argument("--list", action="store_true", help="list the scenarios and their promises")
    parser.add_argument("--soak", type=float, metavar="MINUTES", help="one graph for MINUTES: episodes back to back, "
                        "a random fault in each, limits checked throughout, each node's RSS and CPU sampled")
    parser.add_argument("--seed", type=int, default=0, help="--soak: seed of the fault draw; --fuzz: of the "
                                                            "random combinations, flips and offsets")
    parser.add_argument("--fuzz", action="store_true", help="sweep corrupted Observation, ActionChunk, JointState "
                        "and Image messages through the nodes' validation, and broken bags through dataset build; "
                        "print accepted/refused/defects per corruption class (no graph)")
    parser.add_argument("--cases", type=int, metavar="N", help="--fuzz: random combinations per target (default "
                        "50); also scales the bag flips (N/5 per size) and swept truncations (N)")
    parser.add_argument("--policy", default="expert", help="'expert' (the bridge's scripted expert, default) or a "
                                                           "checkpoint: the policy every scenario runs with")
    parser.add_argument("--checkpoint", default=DEFAULT_POLICY, help="with --policy expert: the checkpoint of the "
                        f"scenarios that need a policy process (default {DEFAULT_POLICY})")
    parser.add_argument("--out", help="directory for faults.json and each scenario's logs (default: a new temp dir)")
    parser.add_argument("--report", metavar="DIR", help="write faults.md (the table) and a plot per scenario")
    parser.add_argument("--verbose", action="store_true", help="echo the nodes' logs to stderr")
    parser.set_defaults(handler=_handler)
