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


def dry_run(root: Path, *stages: str) -> list[list[str]]:
    """The commands the pipeline would run, each split into its words (the log lines left out)."""
    out = subprocess.run(["bash", str(SCRIPT), "--root", str(root), "--dry-run", *stages], capture_output=True,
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
    assert kinds.count(("train", "vla")) == 6
    assert kinds.count(("vla", "validate")) == 6
    assert sum(k[0] == "eval" for k in kinds) == 6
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


def test_the_evaluations_cover_every_task_of_the_suite():
    commands = dry_run(Path("/nonexistent/root"), "eval")
    assert {option(c, "--tasks") for c in commands} == {",".join(sorted(load_suite().tasks))}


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
