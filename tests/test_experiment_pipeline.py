"""tools/experiments/abc_pipeline.sh: the learning results end to end, resumable; checked by its dry run."""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

from ssm_vla.lam.config import ABLATIONS as LAM_ABLATIONS
from ssm_vla.tasks.suite import load_suite
from ssm_vla.vla.config import ABLATIONS as VLA_ABLATIONS
from ssm_vla.vla.config import PRESETS as VLA_PRESETS

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "experiments" / "abc_pipeline.sh"


def dry_run(root: Path, *stages: str, runs: str | None = None) -> list[list[str]]:
    """The commands the pipeline would run, each split into its words (the log lines left out)."""
    only = ["--runs", runs] if runs else []
    out = subprocess.run(["bash", str(SCRIPT), "--root", str(root), *only, "--dry-run", *stages], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    return [shlex.split(line) for line in out.splitlines() if "ssm-vla " in line and not line[:4].isdigit()]


def option(words: list[str], name: str) -> str | None:
    return words[words.index(name) + 1] if name in words else None


def subcommand(words: list[str]) -> list[str]:
    start = next(i for i, w in enumerate(words) if w.endswith("ssm-vla"))
    return words[start + 1:start + 3]


def test_a_dry_run_plans_every_stage_and_writes_nothing(tmp_path):
    commands = dry_run(tmp_path / "root")
    kinds = [tuple(subcommand(c)) for c in commands]
    assert kinds.count(("collect", "--all")) == 3
    assert kinds.count(("dataset", "build")) == 1
    assert kinds.count(("train", "lam")) == 2
    assert kinds.count(("train", "vla")) == 7  # the six of the comparison, and the candidate
    assert kinds.count(("vla", "validate")) == 7
    assert sum(k[0] == "eval" for k in kinds) == 8  # six on A, two on B at tuning seeds
    assert sum(k[0] == "compare" for k in kinds) == 2
    assert not (tmp_path / "root").exists()


def test_demonstrations_come_from_the_training_variants_only_and_evaluations_from_a():
    commands = dry_run(Path("/nonexistent/root"), "collect", "eval")
    collected = {option(c, "--variant") for c in commands if subcommand(c)[0] == "collect"}
    evaluated = {option(c, "--variant") for c in commands if subcommand(c)[0] == "eval"}
    assert collected == {"A", "B", "C"}
    assert evaluated == {"A"}  # D stays unseen: it is for the final report alone


def test_the_trainings_use_the_library_s_presets_and_ablations():
    commands = [c for c in dry_run(Path("/nonexistent/root"), "lam", "vla") if subcommand(c)[0] == "train"]
    vla = [c for c in commands if subcommand(c)[1] == "vla"]
    assert {option(c, "--ablation") for c in vla} - {None} == set(VLA_ABLATIONS)  # the paper's four, each once
    assert all(option(c, "--config") in VLA_PRESETS for c in vla)
    assert all(option(c, "--ablation") in LAM_ABLATIONS for c in commands if "lam" in subcommand(c) and
               "--ablation" in c)


def test_the_candidate_is_chosen_on_b_at_tuning_seeds_against_the_shipped_model_on_the_same_episodes():
    commands = dry_run(Path("/nonexistent/root"), "candidates")
    evals = [c for c in commands if subcommand(c)[0] == "eval"]
    assert {option(c, "--variant") for c in evals} == {"B"}
    assert len({option(c, "--seed") for c in evals}) == 1 and int(option(evals[0], "--seed")) >= 300000
    assert [Path(option(c, "--checkpoint")).name for c in evals] == ["vla-tiny", "vla-tiny-q10x"]
    (compare,) = [c for c in commands if subcommand(c)[0] == "compare"]
    assert option(compare, "--claim") == "vla-tiny-q10x>vla-tiny"


def test_the_paper_s_ordering_is_stated_as_claims_over_the_six_runs():
    (compare,) = dry_run(Path("/nonexistent/root"), "compare")
    names = option(compare, "--names").split(",")
    claims = [compare[i + 1] for i, w in enumerate(compare) if w == "--claim"]
    assert len(names) == 6 and len(claims) == 7
    assert all(side in names for claim in claims for side in claim.split("@")[0].split(">"))


def test_runs_limits_the_trainings_evaluations_and_claims_to_the_runs_named():
    commands = dry_run(Path("/nonexistent/root"), "lam", "vla", "eval", "compare",
                       runs="vla-tiny,vla-causal,vla-no-depth")
    trained = [Path(option(c, "--out")).name for c in commands if subcommand(c)[0] == "train"]
    evaluated = [Path(option(c, "--checkpoint")).name for c in commands if subcommand(c)[0] == "eval"]
    (compare,) = [c for c in commands if subcommand(c)[0] == "compare"]
    claims = [compare[i + 1] for i, w in enumerate(compare) if w == "--claim"]
    assert trained == ["lam-tiny", "vla-tiny", "vla-causal", "vla-no-depth"]  # no one-frame LAM: no run reads it
    assert evaluated == ["vla-tiny", "vla-causal", "vla-no-depth"]
    assert option(compare, "--names") == "SSM-VLA tiny,causal attention,w/o depth"
    assert claims == ["SSM-VLA tiny>causal attention", "w/o depth>causal attention",
                      "SSM-VLA tiny>w/o depth@open_drawer,close_drawer,put_block_in_drawer"]


def test_an_unknown_run_is_refused_with_exit_2(tmp_path):
    result = subprocess.run(["bash", str(SCRIPT), "--root", str(tmp_path), "--runs", "vla-tiny,vla-huge", "--dry-run"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown run 'vla-huge'" in result.stderr


def test_the_evaluations_cover_every_task_of_the_suite():
    commands = dry_run(Path("/nonexistent/root"), "eval", "candidates")
    assert {option(c, "--tasks") for c in commands if subcommand(c)[0] == "eval"} == {
        ",".join(sorted(load_suite().tasks))}


def test_a_step_whose_result_is_on_disk_is_skipped(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "collectA.json").write_text('{"episodes": 200}\n')
    variants = [option(c, "--variant") for c in dry_run(tmp_path, "collect")]
    assert variants == ["B", "C"]


def test_an_unknown_stage_is_refused_with_exit_2(tmp_path):
    result = subprocess.run(["bash", str(SCRIPT), "--root", str(tmp_path), "--dry-run", "evaluate"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown stage 'evaluate'" in result.stderr


FAKE_SSM = """#!/usr/bin/env bash
# Stands in for ssm-vla: records which step ran when, and prints the --json object a step keeps.
args=("$@")
for i in "${!args[@]}"; do
  case ${args[i]} in
    --out) name=$(basename "${args[i+1]}") ;;
    --ckpt) name=$(basename "${args[i+1]}").validate ;;
  esac
done
echo "start $name $(date +%s.%N)" >> "$FAKE_LOG"
sleep 0.3
[[ $name == vla-no-depth ]] && sleep 3  # the last training ends after the others have been validated
echo "end $name $(date +%s.%N)" >> "$FAKE_LOG"
echo '{"ok": true}'
"""


def run_copies(root: Path, copies: int, *stages: str) -> list[tuple[str, str, float]]:
    """Start `copies` copies of the pipeline at once on a stand-in ssm-vla; the (event, step, time) they logged."""
    fake = root / "fake-ssm-vla"
    root.mkdir(parents=True, exist_ok=True)
    fake.write_text(FAKE_SSM)
    fake.chmod(0o755)
    env = {"PATH": "/usr/bin:/bin", "SSM_VLA": str(fake), "FAKE_LOG": str(root / "fake.log")}
    procs = [subprocess.Popen(["bash", str(SCRIPT), "--root", str(root), *stages], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(copies)]
    for proc in procs:
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, out
    return [(event, name, float(t)) for event, name, t in
            (line.split() for line in (root / "fake.log").read_text().splitlines())]


def test_copies_side_by_side_run_each_step_once(tmp_path):
    events = run_copies(tmp_path / "root", 2, "vla")
    started = sorted(name for event, name, _ in events if event == "start")
    assert started == sorted(["vla-tiny", "vla-act", "vla-no-lam", "vla-lam1f", "vla-causal", "vla-no-depth"])
    assert all((tmp_path / "root" / "runs" / f"{name}.train.json").read_text().strip() == '{"ok": true}'
               for name in started)


def test_copies_share_the_work_of_a_stage(tmp_path):
    events = run_copies(tmp_path / "root", 2, "vla")
    spans = {name: [t for event, n, t in events if n == name] for _, name, _ in events}
    assert any(s[0] < t[1] and t[0] < s[1] for a, s in spans.items() for b, t in spans.items() if a != b)


def test_a_copy_waits_for_the_steps_another_took_before_its_next_stage(tmp_path):
    events = run_copies(tmp_path / "root", 2, "lam", "vla")
    last_lam_end = max(t for event, name, t in events if event == "end" and name.startswith("lam-"))
    first_vla = min(t for event, name, t in events if event == "start" and name.startswith("vla-"))
    assert first_vla > last_lam_end


def test_a_run_is_validated_and_evaluated_once_its_own_training_is_done(tmp_path):
    events = run_copies(tmp_path / "root", 2, "vla", "validate", "eval")
    end = {name: t for event, name, t in events if event == "end"}
    start = {name: t for event, name, t in events if event == "start"}
    runs = [name for name in start if name.startswith("vla-") and "." not in name and not name.endswith("-single")]
    assert len(runs) == 6
    assert all(start[f"{run}.validate"] > end[run] and start[f"{run}-A-single"] > end[run] for run in runs)


def test_a_copy_validates_the_runs_already_trained_while_the_other_trains_the_last(tmp_path):
    events = run_copies(tmp_path / "root", 2, "vla", "validate")
    last_training_end = max(t for event, name, t in events if event == "end" and "validate" not in name)
    first_validation = min(t for event, name, t in events if event == "start" and "validate" in name)
    assert first_validation < last_training_end  # the fake's vla-no-depth trains 3 s longer than the others


def test_a_copy_evaluates_the_runs_already_trained_while_the_other_trains_the_last(tmp_path):
    events = run_copies(tmp_path / "root", 2, "vla", "validate", "eval")
    last_training_end = max(t for event, name, t in events if event == "end" and name.startswith("vla-")
                            and "." not in name and not name.endswith("-single"))
    first_evaluation = min(t for event, name, t in events if event == "start" and name.endswith("-single"))
    assert first_evaluation < last_training_end
