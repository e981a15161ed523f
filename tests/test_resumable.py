"""A long run's output directory that a rerun goes on from: settings kept, one line per finished item."""

from __future__ import annotations

import pytest

from ssm_vla_policy.resumable import ResumableRun, SettingsMismatch


def test_a_rerun_with_the_same_settings_sees_the_items_finished_before(tmp_path):
    run = ResumableRun(tmp_path / "out", {"variant": "A"}, "run.json", "items.jsonl")
    run.add({"seed": 1})
    run.add({"seed": 2})
    assert ResumableRun(tmp_path / "out", {"variant": "A"}, "run.json", "items.jsonl").finished() == [
        {"seed": 1}, {"seed": 2}]


def test_a_line_cut_short_by_a_kill_is_skipped(tmp_path):
    run = ResumableRun(tmp_path, {"variant": "A"}, "run.json", "items.jsonl")
    run.add({"seed": 1})
    with (tmp_path / "items.jsonl").open("a") as f:
        f.write('{"seed": 2, "tas')
    assert run.finished() == [{"seed": 1}]


def test_other_settings_are_refused_naming_each_change(tmp_path):
    ResumableRun(tmp_path, {"variant": "A", "seed": 0}, "run.json", "items.jsonl")
    with pytest.raises(SettingsMismatch, match=r"holds a collection with other settings \(variant: 'A' there, 'D' now\)"):
        ResumableRun(tmp_path, {"variant": "D", "seed": 0}, "run.json", "items.jsonl", "a collection")
