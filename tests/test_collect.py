"""`ssm-vla collect`: scripted demonstrations through the whole graph, one bag per episode."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from cli_helpers import single_json_object, ssm_vla
from ssm_vla.data.bags import open_episode
from ssm_vla.provenance import code_revision
from ssm_vla.data.dataset import Dataset, build_dataset, find_bags

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    out = tmp_path_factory.mktemp("collect") / "bags"
    result = ssm_vla("collect", "--task", "open_drawer", "--episodes", "1", "--out", str(out), "--json",
                     timeout=240)
    return out, result


def test_a_successful_episode_is_one_complete_bag(collected):
    out, result = collected
    summary = single_json_object(result.stdout)
    assert result.returncode == 0, result.stderr[-2000:]
    assert summary["episodes"] == 1 and summary["successes"] == 1
    episode = open_episode(summary["bags"][0]["bag"])
    assert episode.state == "complete"
    meta = episode.metadata
    assert (meta.tasks, meta.success, meta.source, meta.variant) == (["open_drawer"], True, "scripted_expert", "A")
    assert meta.instructions and meta.action_space == "ee_delta@1"
    assert set(meta.cameras) == {"scene", "wrist"}
    assert json.loads((out / "collect.json").read_text())["success_rate"] == 1.0


def test_the_bag_holds_what_training_needs(collected):
    _, result = collected
    episode = open_episode(single_json_object(result.stdout)["bags"][0]["bag"])
    for topic in ("/observation", "/joint_ctrl_single", "/episode_status", "/action_chunk", "/joint_states_single"):
        assert episode.topics[topic].count > 0, topic


def test_the_bag_becomes_a_dataset_with_the_demonstrated_motion(collected, tmp_path):
    out, _ = collected
    report = build_dataset(find_bags(out), tmp_path / "ds", progress=False)
    assert report.episodes == 1 and not report.refused
    dataset = Dataset(tmp_path / "ds")
    arrays = dataset.load(0)
    assert dataset.episodes[0]["success"] is True
    assert arrays["rgb.scene"].shape[0] == dataset.episodes[0]["length"] > 20
    # Out to the handle, then the drawer is pulled along -x: the TCP comes back well over 5 cm.
    x = np.cumsum(arrays["actions"][:, 0])
    assert x.max() - x[-1] > 0.05


def test_an_episode_that_runs_out_of_time_is_kept_and_marked(tmp_path):
    out = tmp_path / "bags"
    result = ssm_vla("collect", "--task", "stack_blocks", "--time-limit", "1", "--out", str(out), "--json",
                     timeout=240)
    summary = single_json_object(result.stdout)
    assert result.returncode == 0, result.stderr[-2000:]
    assert summary["successes"] == 0 and "not done after 1 s" in summary["bags"][0]["reason"]
    episode = open_episode(summary["bags"][0]["bag"])
    assert episode.metadata.success is False and "not done" in episode.metadata.failure_reason


def test_an_unknown_task_is_refused_before_anything_starts(tmp_path):
    result = ssm_vla("collect", "--task", "juggle", "--out", str(tmp_path / "bags"), "--json")
    assert result.returncode != 0 and "juggle" in single_json_object(result.stdout)["error"]
    assert not (tmp_path / "bags").exists()


def test_collecting_into_a_directory_with_bags_is_refused(tmp_path):
    (tmp_path / "bags" / "old").mkdir(parents=True)
    result = ssm_vla("collect", "--task", "open_drawer", "--out", str(tmp_path / "bags"))
    assert result.returncode == 2 and "not empty" in result.stderr and "--resume" in result.stderr


def test_a_resumed_collection_keeps_the_finished_episodes_and_records_only_the_rest(tmp_path):
    out = tmp_path / "bags"
    args = ["collect", "--task", "stack_blocks", "--time-limit", "1", "--out", str(out), "--json"]
    first = single_json_object(ssm_vla(*args, "--episodes", "1", timeout=240).stdout)
    assert first["episodes"] == 1, first
    more = ssm_vla(*args, "--episodes", "2", "--resume", timeout=240)
    assert more.returncode == 0, more.stderr[-2000:]
    summary = single_json_object(more.stdout)
    assert summary["resumed_episodes"] == 1 and summary["episodes"] == summary["planned"] == 2
    assert summary["ros_domain"] != int(os.environ["ROS_DOMAIN_ID"])  # a graph of its own: never two on one domain
    assert summary["code_revisions"] == [code_revision()]  # the code that recorded every episode, resumed ones too
    assert [b["seed"] for b in summary["bags"]] == [0, 1] and summary["bags"][0] == first["bags"][0]
    assert len([p for p in out.iterdir() if p.name.startswith("episode_")]) == 2


def test_resuming_a_finished_collection_records_nothing_and_starts_no_graph(tmp_path):
    out = tmp_path / "bags"
    args = ["collect", "--task", "stack_blocks", "--time-limit", "1", "--episodes", "1", "--out", str(out), "--json"]
    first = single_json_object(ssm_vla(*args, timeout=240).stdout)
    again = ssm_vla(*args, "--resume", timeout=60)
    assert again.returncode == 0, again.stderr[-2000:]
    summary = single_json_object(again.stdout)
    assert summary["note"] == "nothing left to record" and summary["wall_s"] == 0 and summary["logs"] == ""
    assert summary["bags"] == first["bags"] and summary["ok"]
    assert len([p for p in out.iterdir() if p.name.startswith("episode_")]) == 1


def test_resuming_a_directory_without_a_journal_is_refused(tmp_path):
    (tmp_path / "bags" / "episode_00000_old").mkdir(parents=True)
    result = ssm_vla("collect", "--task", "open_drawer", "--out", str(tmp_path / "bags"), "--resume")
    assert result.returncode == 2 and "no resumable collection" in result.stderr
    assert [p.name for p in (tmp_path / "bags").iterdir()] == ["episode_00000_old"]


def test_resuming_with_other_settings_is_refused_naming_them(tmp_path):
    out = tmp_path / "bags"
    args = ["collect", "--task", "stack_blocks", "--time-limit", "1", "--out", str(out)]
    assert ssm_vla(*args, timeout=240).returncode == 0
    again = ssm_vla(*args, "--variant", "B", "--resume", timeout=240)
    assert again.returncode == 2 and "variant: 'A' there, 'B' now" in again.stderr
