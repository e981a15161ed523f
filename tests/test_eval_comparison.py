"""Evaluation runs side by side: only runs of the same episodes compare; rates carry intervals; paired tests."""

from __future__ import annotations

import json

import pytest
from cli_helpers import single_json_object, ssm_vla
from ssm_vla_policy.eval_comparison import (
    Claim,
    ComparisonError,
    compare,
    format_p_value,
    holm_adjusted,
    load_run,
    markdown,
    mcnemar_exact_p,
    wilson_interval,
    write_bars,
)

TASKS = ("open_drawer", "lift_blue_block")


def eval_dir(root, name, solved, variant="A", seeds=range(100000, 100008), time_limit=20.0):
    """An `ssm-vla eval --out` directory of single-task episodes; `solved`: the seeds whose episode succeeded."""
    chains, per_task = [], {}
    for i, seed in enumerate(seeds):
        task = TASKS[i % 2]
        success = seed in solved
        chains.append({"seed": seed, "tasks": [task], "completed": int(success),
                       "subtasks": [{"task": task, "instruction": task, "success": success, "sim_s": 5.0}]})
        t = per_task.setdefault(task, {"episodes": 0, "successes": 0})
        t["episodes"] += 1
        t["successes"] += success
    summary = {"variant": variant, "chain_length": 1, "timing": "lockstep", "policy_latency_s": 0.05,
               "time_limit_s": time_limit, "seed": seeds[0], "checkpoint": f"/runs/{name}",
               "avg_len": sum(c["completed"] for c in chains) / len(chains), "success_after": [0.0],
               "per_task": per_task, "chain_results": chains}
    out = root / name
    out.mkdir()
    (out / "eval.json").write_text(json.dumps(summary))
    return out


def journal_dir(root, name, solved, seeds=range(100000, 100004)):
    """The --out directory of an `ssm-vla eval` stopped before its summary: only the journal and its settings."""
    out = root / name
    out.mkdir()
    (out / "eval_run.json").write_text(json.dumps({"policy": "model", "checkpoint": f"/runs/{name}", "variant": "A",
                                                   "timing": "lockstep", "latency_s": 0.05, "time_limit_s": 20.0}))
    with open(out / "chains.jsonl", "w") as journal:
        for i, seed in enumerate(seeds):
            task, success = TASKS[i % 2], seed in solved
            journal.write(json.dumps({"seed": seed, "tasks": [task], "completed": int(success), "wall_s": 9.0,
                                      "subtasks": [{"task": task, "instruction": task, "success": success,
                                                    "sim_s": 5.0}]}) + "\n")
    return out


def test_runs_of_the_same_episodes_give_per_task_counts_totals_and_a_paired_test(tmp_path):
    ref = load_run(eval_dir(tmp_path, "full", solved={100000, 100001, 100002, 100003, 100004, 100005}))
    other = load_run(eval_dir(tmp_path, "ablation", solved={100000}))
    table = compare([ref, other])
    full, ablation = table["runs"]
    assert (full["successes"], full["episodes"], ablation["successes"]) == (6, 8, 1)
    assert full["per_task"]["open_drawer"] == {"successes": 3, "episodes": 4}
    assert ablation["against_reference"] == {"reference": "full", "only_this_solved": 0,
                                             "only_reference_solved": 5, "mcnemar_p": 0.0625}
    text = markdown(table)
    assert "| `open_drawer` | 3 / 4 | 1 / 4 |" in text and "p = 0.062" in text


def test_runs_under_another_protocol_are_refused_naming_the_setting(tmp_path):
    runs = [load_run(eval_dir(tmp_path, "a", set())), load_run(eval_dir(tmp_path, "b", set(), variant="D"))]
    with pytest.raises(ComparisonError, match="differ in variant: a 'A', b 'D'"):
        compare(runs)


def test_runs_of_other_episodes_are_refused(tmp_path):
    runs = [load_run(eval_dir(tmp_path, "a", set())),
            load_run(eval_dir(tmp_path, "b", set(), seeds=range(100000, 100006)))]
    with pytest.raises(ComparisonError, match="did not attempt the same episodes: 2 only in a"):
        compare(runs)


def test_a_directory_without_an_evaluation_is_named(tmp_path):
    with pytest.raises(ComparisonError, match=f"{tmp_path / 'eval.json'}: no such file"):
        load_run(tmp_path)


@pytest.mark.parametrize("successes,n,expected", [(0, 20, (0.0, 0.1611)), (20, 20, (0.8389, 1.0)),
                                                  (10, 20, (0.2993, 0.7007))])
def test_the_wilson_interval_matches_the_published_values(successes, n, expected):
    assert wilson_interval(successes, n) == pytest.approx(expected, abs=1e-4)


@pytest.mark.parametrize("only_a,only_b,p", [(0, 0, 1.0), (0, 6, 0.03125), (3, 3, 1.0), (1, 9, 0.021484375)])
def test_the_exact_mcnemar_p_is_the_two_sided_binomial_tail(only_a, only_b, p):
    assert mcnemar_exact_p(only_a, only_b) == pytest.approx(p)


def test_the_figure_is_written(tmp_path):
    table = compare([load_run(eval_dir(tmp_path, "a", {100000})), load_run(eval_dir(tmp_path, "b", {100001}))])
    assert write_bars(table, tmp_path / "fig" / "compare.png").stat().st_size > 5000


def test_ssm_vla_compare_prints_the_table_and_refuses_a_mismatch_in_one_line(tmp_path):
    a, b = eval_dir(tmp_path, "a", {100000}), eval_dir(tmp_path, "b", {100001, 100002})
    done = ssm_vla("compare", str(a), str(b), "--names", "tiny,act", "--figure", str(tmp_path / "c.png"), "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)
    assert [r["name"] for r in result["runs"]] == ["tiny", "act"] and (tmp_path / "c.png").exists()
    c = eval_dir(tmp_path, "c", set(), time_limit=30.0)
    refused = ssm_vla("compare", str(a), str(c))
    assert refused.returncode == 2 and "differ in time_limit_s" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1, refused.stderr


def test_a_p_value_too_small_for_three_decimals_is_printed_with_its_exponent():
    assert format_p_value(0.0625) == "p = 0.062" and format_p_value(2.1e-6) == "p = 2.1e-06"


def test_a_very_small_p_keeps_its_digits_in_the_table_and_the_json(tmp_path):
    seeds = range(100000, 100040)
    full = load_run(eval_dir(tmp_path, "full", set(seeds), seeds=seeds))
    none = load_run(eval_dir(tmp_path, "none", set(), seeds=seeds))
    table = compare([full, none], claims=[Claim.parse("full>none")])
    (claim,) = table["claims"]
    assert claim["mcnemar_p"] == pytest.approx(2 / 2**40, rel=0.05) and claim["holm_p"] == claim["mcnemar_p"]
    assert table["runs"][1]["against_reference"]["mcnemar_p"] == claim["mcnemar_p"]
    assert "p = 1.8e-12" in markdown(table) and "p = 0.0e+00" not in markdown(table)


def test_a_run_stopped_before_its_summary_is_read_from_its_journal(tmp_path):
    run = load_run(journal_dir(tmp_path, "running", solved={100000, 100001, 100003}))
    assert not run.finished and len(run.chains) == 4
    assert run.summary["per_task"]["lift_blue_block"]["successes"] == 2 and run.summary["avg_len"] == 0.75
    assert run.summary["policy_latency_s"] == 0.05 and run.summary["chain_length"] == 1


def test_runs_of_other_episodes_compare_on_the_ones_they_share_when_asked(tmp_path):
    full = load_run(eval_dir(tmp_path, "full", solved={100000, 100001, 100002, 100006}))
    stopped = load_run(journal_dir(tmp_path, "stopped", solved={100000}))
    with pytest.raises(ComparisonError, match="--common"):
        compare([full, stopped])
    table = compare([full, stopped], common=True)
    ref, other = table["runs"]
    assert table["protocol"]["episodes"] == 4 and (ref["successes"], ref["episodes"]) == (3, 4)
    assert ref["per_task"]["open_drawer"] == {"successes": 2, "episodes": 2}  # 100006 is not among the shared
    assert other["against_reference"]["only_reference_solved"] == 2 and not other["finished"]
    assert markdown(table).startswith("On the 4 episodes every run attempted (unfinished: stopped):")


def test_runs_with_no_episode_in_common_are_refused(tmp_path):
    a = load_run(eval_dir(tmp_path, "a", set()))
    b = load_run(journal_dir(tmp_path, "b", set(), seeds=range(200000, 200002)))
    with pytest.raises(ComparisonError, match="no episode in common: a, b"):
        compare([a, b], common=True)


def test_a_journal_without_its_settings_is_named(tmp_path):
    out = journal_dir(tmp_path, "bare", set())
    (out / "eval_run.json").unlink()
    with pytest.raises(ComparisonError, match=f"{out / 'eval_run.json'}: no such file"):
        load_run(out)


def test_ssm_vla_compare_common_scores_the_shared_episodes(tmp_path):
    a, b = eval_dir(tmp_path, "a", {100000, 100005}), journal_dir(tmp_path, "b", {100001})
    done = ssm_vla("compare", str(a), str(b), "--common", "--json")
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)
    assert result["common_episodes_only"] and [r["episodes"] for r in result["runs"]] == [4, 4]


SEEDS_16 = range(100000, 100016)  # open_drawer at even seeds, lift_blue_block at odd ones


def claim_runs(tmp_path):
    """`full` solves 8 of 16 episodes that `ablation` fails, all of them drawer episodes, and both solve 100001."""
    full = load_run(eval_dir(tmp_path, "full", {*range(100000, 100016, 2), 100001}, seeds=SEEDS_16))
    ablation = load_run(eval_dir(tmp_path, "ablation", {100001}, seeds=SEEDS_16))
    return full, ablation


def test_a_claim_that_the_episodes_bear_out_holds(tmp_path):
    (claim,) = compare(list(claim_runs(tmp_path)), claims=[Claim.parse("full>ablation")])["claims"]
    assert (claim["episodes"], claim["better_successes"], claim["worse_successes"]) == (16, 9, 1)
    assert (claim["only_better_solved"], claim["only_worse_solved"]) == (8, 0)
    assert claim["mcnemar_p"] == 0.0078 and claim["holm_p"] == 0.0078 and claim["verdict"] == "holds"


def test_the_opposite_claim_is_reversed(tmp_path):
    (claim,) = compare(list(claim_runs(tmp_path)), claims=[Claim.parse("ablation>full")])["claims"]
    assert claim["verdict"] == "reversed"


def test_a_claim_on_tasks_counts_only_their_episodes(tmp_path):
    claims = [Claim.parse("full>ablation@lift_blue_block"), Claim.parse("full > ablation @ open_drawer")]
    lift, drawer = compare(list(claim_runs(tmp_path)), claims=claims)["claims"]
    assert (lift["episodes"], lift["better_successes"], lift["worse_successes"]) == (8, 1, 1)
    assert lift["verdict"] == "undecided: tie" and lift["mcnemar_p"] == 1.0
    assert (drawer["episodes"], drawer["only_better_solved"]) == (8, 8) and drawer["tasks"] == ["open_drawer"]


def test_a_difference_too_small_for_its_episodes_is_undecided_with_its_direction(tmp_path):
    full = load_run(eval_dir(tmp_path, "full", {100000, 100001, 100002}))
    other = load_run(eval_dir(tmp_path, "other", {100000}))
    same, opposite = compare([full, other], claims=[Claim.parse("full>other"), Claim.parse("other>full")])["claims"]
    assert same["verdict"] == "undecided: same direction" and opposite["verdict"] == "undecided: opposite direction"


def test_holms_correction_scales_the_smallest_p_by_the_claim_count_and_keeps_the_order():
    assert holm_adjusted([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm_adjusted([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_a_claim_significant_alone_can_be_undecided_among_many(tmp_path):
    full, ablation = claim_runs(tmp_path)
    eight = [Claim.parse("full>ablation@open_drawer")] + [Claim.parse("full>ablation@lift_blue_block")] * 7
    drawer = compare([full, ablation], claims=eight)["claims"][0]
    assert drawer["mcnemar_p"] == 0.0078 and drawer["holm_p"] == 0.0625
    assert drawer["verdict"] == "undecided: same direction"


@pytest.mark.parametrize("text, message", [
    ("full", "write it as BETTER>WORSE"), ("full>", "write it as BETTER>WORSE"), ("a>b>c", "write it as BETTER>WORSE"),
    ("full>ablation@", "no task after '@'"), ("full>act", "no run is named 'act' (runs: full, ablation)"),
    ("full>ablation@stack_blocks", "no episode of stack_blocks"),
])
def test_a_malformed_claim_is_refused_naming_what_is_wrong(tmp_path, text, message):
    with pytest.raises(ComparisonError, match=message.replace("(", r"\(").replace(")", r"\)")):
        compare(list(claim_runs(tmp_path)), claims=[Claim.parse(text)])


def test_ssm_vla_compare_prints_the_claims_under_the_table(tmp_path):
    a = eval_dir(tmp_path, "a", {*range(100000, 100016, 2), 100001}, seeds=SEEDS_16)
    b = eval_dir(tmp_path, "b", {100001}, seeds=SEEDS_16)
    done = ssm_vla("compare", str(a), str(b), "--names", "full model,w/o depth", "--claim",
                   "full model>w/o depth@open_drawer")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "| full model > w/o depth on open_drawer | 8 | 8 / 0 | 8 / 0 | p = 0.008 | p = 0.008 | holds |" in done.stdout
    refused = ssm_vla("compare", str(a), str(b), "--claim", "a>c")
    assert refused.returncode == 2 and "no run is named 'c'" in refused.stderr


def test_the_node_figures_of_each_run_are_shown_and_a_journal_without_them_gets_dashes(tmp_path):
    full = eval_dir(tmp_path, "full", {100000})
    summary = json.loads((full / "eval.json").read_text())
    summary.update(latency_p50_ms=112.5, latency_p99_ms=480.0, late_chunk_holds=0, executor_holds=17)
    (full / "eval.json").write_text(json.dumps(summary))
    table = compare([load_run(full), load_run(journal_dir(tmp_path, "running", set()))], common=True)
    assert table["runs"][0]["node"] == {"latency_p50_ms": 112.5, "latency_p99_ms": 480.0, "late_chunk_holds": 0,
                                        "executor_holds": 17}
    text = markdown(table)
    assert "| policy latency p50 / p99 (ms) | 112.5 / 480 | - / - |" in text
    assert "| executor holds: for a late chunk / all | 0 / 17 | - / - |" in text


def test_runs_without_node_figures_get_no_node_rows(tmp_path):
    table = compare([load_run(eval_dir(tmp_path, "a", {100000})), load_run(eval_dir(tmp_path, "b", set()))])
    assert "policy latency" not in markdown(table)
