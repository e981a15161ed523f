"""Bags -> training data: executed actions, frames, splits, statistics, refused bags, windows, feature cache."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from cli_helpers import single_json_object, ssm_vla
from ssm_vla.action_space import actions_from_poses, get_action_space
from ssm_vla.data.bags import BagError, open_episode
from ssm_vla.data.dataset import Dataset, DatasetConfig, DatasetError, build_dataset, find_bags, split_episodes
from ssm_vla.data.episode_arrays import extract_episode
from ssm_vla.data.features import FeatureCache
from ssm_vla.data.windows import WindowDataset, WindowSpec, window_starts
from ssm_vla.robot.kinematics import PiperKinematics
from synthetic_bags import Faults, Recipe, arm_at, frame_pixels, gripper_command_at, write_episode

PERIOD = 0.1


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    for i in range(4):
        write_episode(root / f"ep{i}", Recipe(seed=i, success=i != 3))
    return root


@pytest.fixture(scope="module")
def dataset(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "ds"
    build_dataset(find_bags(bags), out, DatasetConfig(val_fraction=0.25), progress=False)
    return Dataset(out)


def extract(path, space="ee_delta@1"):
    return extract_episode(open_episode(path), PERIOD, space)


def test_one_step_per_control_period(bags):
    arrays = extract(bags / "ep0")
    assert arrays.length == 30
    np.testing.assert_allclose(np.diff(arrays.time_s), PERIOD, atol=1e-9)


def test_ee_delta_actions_are_the_measured_tcp_motion_to_the_next_step(bags):
    arrays = extract(bags / "ep0")
    kin = PiperKinematics()
    k = 5
    start, end = kin.forward(arm_at(k * PERIOD)), kin.forward(arm_at((k + 1) * PERIOD))
    expected = actions_from_poses(get_action_space("ee_delta@1"), end[None], np.array([0.0]), start_pose=start)[0]
    np.testing.assert_allclose(arrays.actions[k, :6], expected[:6], atol=1e-6)


def test_the_gripper_column_is_the_commanded_opening_not_the_measured_one(bags):
    arrays = extract(bags / "ep0")
    for k in (3, 20):
        assert arrays.actions[k, 6] == pytest.approx(gripper_command_at((k + 1) * PERIOD))
    assert arrays.proprio[20, 6] == pytest.approx(0.02)  # the measured opening, closed on an object


def test_joint_absolute_actions_are_the_next_measured_joints(bags):
    arrays = extract(bags / "ep0", "joint_absolute@1")
    np.testing.assert_allclose(arrays.actions[4, :6], arm_at(5 * PERIOD), atol=1e-9)


def test_frames_are_aligned_and_depth_is_stored_in_millimetres(bags):
    arrays = extract(bags / "ep0")
    rgb, depth = frame_pixels(7, 1, 16, 24)
    np.testing.assert_array_equal(arrays.rgb["wrist"][7], rgb)
    assert arrays.depth_mm["wrist"][7][5, 5] == round(depth[5, 5] * 1000)
    assert arrays.depth_mm["wrist"][7][0, 0] == 0  # NaN: no return


def test_messages_of_the_previous_episode_are_dropped_and_missing_instructions_filled(bags):
    arrays = extract(bags / "ep0")
    assert arrays.instruction[0] == "lift the blue block"  # taken from the episode status
    assert arrays.subtask[0] == 0 and arrays.subtask[-1] == 1


def test_a_gap_in_the_observations_is_refused_with_its_time(tmp_path):
    write_episode(tmp_path / "gap", Recipe(faults=Faults(skip_observations=(10, 11, 12))))
    with pytest.raises(BagError, match=r"topic /observation: no observation within 0.050 s of t=1"):
        extract(tmp_path / "gap")


def test_the_dataset_index_describes_every_episode(dataset):
    info = dataset.info()
    assert info["episodes"] == 4 and info["frames"] == 120
    assert info["successes"] == 3 and info["per_task"]["lift_blue_block"]["success_rate"] == 0.75
    assert info["cameras"] == {"scene": [16, 24], "wrist": [16, 24]}
    assert dataset.episodes[3]["success"] is False


def test_the_split_is_by_episode_and_deterministic():
    assert split_episodes(10, 0.2, seed=1) == split_episodes(10, 0.2, seed=1)
    assert split_episodes(10, 0.2, seed=1).count("val") == 2
    assert split_episodes(2, 0.1, seed=0).count("val") == 1
    assert split_episodes(1, 0.1, seed=0) == ["train"]


def test_statistics_come_from_successful_training_episodes(dataset):
    learn = [e["index"] for e in dataset.episodes if e["split"] == "train" and e["success"]]
    actions = np.concatenate([dataset.load(i)["actions"] for i in learn])
    np.testing.assert_allclose(dataset.index["stats"]["actions"]["mean"], actions.mean(0), rtol=1e-5, atol=1e-7)


def test_bad_bags_are_refused_by_name_and_the_good_ones_kept(tmp_path):
    write_episode(tmp_path / "good", Recipe())
    write_episode(tmp_path / "bgr", Recipe(faults=Faults(rgb_encoding="bgr8")))
    write_episode(tmp_path / "backwards", Recipe(faults=Faults(backwards_at=12)))
    write_episode(tmp_path / "resized", Recipe(faults=Faults(size_change_at=5)))
    write_episode(tmp_path / "no_commands", Recipe(faults=Faults(skip_topics=("joint_ctrl_single",))))
    write_episode(tmp_path / "truncated", Recipe())
    mcap = tmp_path / "truncated" / "truncated.mcap"
    mcap.write_bytes(mcap.read_bytes()[:200])
    (tmp_path / "truncated" / "metadata.yaml").unlink()
    report = build_dataset(find_bags(tmp_path), tmp_path / "ds", progress=False)
    assert report.episodes == 1
    refused = "\n".join(report.refused)
    for bag, words in (("bgr", "rgb8"), ("backwards", "backwards"), ("resized", "size"),
                       ("no_commands", "joint_ctrl_single"), ("truncated", "truncated")):
        assert any(bag in line and words in line for line in report.refused), (bag, refused)
    assert Dataset(tmp_path / "ds").episodes[0]["bag"].endswith("good")


def test_building_over_an_existing_dataset_is_refused(dataset, bags):
    with pytest.raises(DatasetError, match="already holds a dataset"):
        build_dataset(find_bags(bags), dataset.root, progress=False)


def test_windows_need_every_future_keyframe_inside_the_episode():
    spec = WindowSpec(history=2, future=3, stride=3, chunk=10)
    assert list(window_starts(30, spec)) == list(range(21))
    assert len(window_starts(9, spec)) == 0


def test_a_window_holds_history_next_future_and_the_action_chunk(dataset):
    spec = WindowSpec(history=2, future=3, stride=3, chunk=10)
    windows = WindowDataset(dataset, spec, split=None, successful_only=False, normalise_actions=False)
    sample = windows[windows.index.index((0, 0))]
    code = lambda step: (step * 7) % 256  # noqa: E731 -- the scene camera's pixel value at a step
    assert [int(f[0, 0, 0]) for f in sample["history.rgb.scene"]] == [code(0), code(0)]  # padded before t=0
    assert int(sample["next.rgb.scene"][0, 0, 0, 0]) == code(1)
    assert [int(f[0, 0, 0]) for f in sample["future.rgb.scene"]] == [code(3), code(6), code(9)]
    assert sample["future.depth.scene"].dtype == torch.float32
    assert sample["future.depth.scene"][0, 5, 5].item() == pytest.approx(0.53, abs=1e-3)
    assert sample["actions"].shape == (10, 7) and sample["action_valid"].all()
    assert sample["instruction"] == "lift the blue block"


def test_action_rows_past_the_end_repeat_the_last_and_are_marked_invalid(dataset):
    windows = WindowDataset(dataset, WindowSpec(chunk=10), split=None, successful_only=False,
                            normalise_actions=False)
    sample = windows[windows.index.index((0, 20))]
    assert sample["action_valid"].tolist() == [True] * 10
    late = windows[windows.index.index((0, 20))]["actions"]
    np.testing.assert_allclose(late.numpy(), dataset.load(0)["actions"][20:30])
    windows_long = WindowDataset(dataset, WindowSpec(chunk=15), split=None, successful_only=False,
                                 normalise_actions=False)
    tail = windows_long[windows_long.index.index((0, 20))]
    assert tail["action_valid"].tolist() == [True] * 10 + [False] * 5
    np.testing.assert_allclose(tail["actions"][10:].numpy(), np.repeat(dataset.load(0)["actions"][-1:], 5, 0))


def test_normalised_actions_round_trip(dataset):
    windows = WindowDataset(dataset, WindowSpec(), split="train")
    raw = dataset.load(windows.index[0][0])["actions"][:10]
    np.testing.assert_allclose(windows.denormalise(windows[0]["actions"].numpy()), raw, atol=1e-6)


def test_failed_episodes_are_left_out_of_training_windows_unless_asked(dataset):
    assert 3 not in WindowDataset(dataset, WindowSpec(), split=None).episodes
    assert 3 in WindowDataset(dataset, WindowSpec(), split=None, successful_only=False).episodes


def _mean_colour(images: torch.Tensor) -> torch.Tensor:
    return images.float().mean(dim=(2, 3), keepdim=True)  # (B, 3, 1, 1)


def test_cached_features_are_what_the_encoder_gives(dataset):
    cache = FeatureCache(dataset, "mean_colour", {"size": [16, 24]})
    cache.build(_mean_colour, batch_size=7, progress=False)
    assert cache.complete()
    steps = np.array([0, 5, 9])
    images = torch.from_numpy(dataset.load(1)["rgb.wrist"][steps]).permute(0, 3, 1, 2)
    torch.testing.assert_close(cache.frames(1, "wrist", steps), _mean_colour(images), atol=0.1, rtol=1e-3)
    windows = WindowDataset(dataset, WindowSpec(), split=None, features=cache)
    assert windows[0]["future.features.scene"].shape == (3, 3, 1, 1)
    assert windows[0]["future.rgb.scene"].shape == (3, 16, 24, 3)  # targets for reconstruction stay


def test_a_changed_encoder_config_gets_a_cache_of_its_own(dataset):
    assert FeatureCache(dataset, "mean_colour", {"size": [16, 24]}).root != FeatureCache(
        dataset, "mean_colour", {"size": [32, 32]}).root


def test_an_interrupted_feature_build_resumes(dataset):
    cache = FeatureCache(dataset, "mean_colour", {"resume": True})
    cache.build(_mean_colour, progress=False)
    first = cache._file(0).stat().st_mtime_ns
    cache._file(2).unlink()
    calls = []
    cache.build(lambda x: calls.append(len(x)) or _mean_colour(x), progress=False)
    assert cache._file(0).stat().st_mtime_ns == first and cache._file(2).exists()
    assert sum(calls) == dataset.episodes[2]["length"] * len(dataset.cameras)


def test_dataset_info_and_view_from_the_command_line(dataset, tmp_path):
    info = single_json_object(ssm_vla("dataset", "info", str(dataset.root), "--json").stdout)
    assert info["episodes"] == 4 and info["per_task"]["lift_blue_block"]["episodes"] == 4
    sheet = tmp_path / "sheet.png"
    result = ssm_vla("dataset", "view", str(dataset.root), "--episode", "1", "--out", str(sheet), "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["out"] == str(sheet) and sheet.stat().st_size > 10_000
    video = tmp_path / "episode.mp4"
    assert ssm_vla("dataset", "view", str(dataset.root), "--out", str(video)).returncode == 0
    assert video.stat().st_size > 1_000


def test_dataset_build_from_the_command_line_reports_refused_bags(bags, tmp_path):
    shutil.copytree(bags / "ep0", tmp_path / "bags" / "ep0")
    write_episode(tmp_path / "bags" / "bad", Recipe(faults=Faults(rgb_encoding="mono16")))
    result = ssm_vla("dataset", "build", str(tmp_path / "bags"), "--out", str(tmp_path / "ds"), "--json")
    data = single_json_object(result.stdout)
    assert result.returncode == 0, result.stderr
    assert data["episodes"] == 1 and len(data["refused"]) >= 1 and "bad" in data["refused"][0]


def test_viewing_a_missing_episode_names_it(dataset, tmp_path):
    result = ssm_vla("dataset", "view", str(dataset.root), "--episode", "9", "--out", str(tmp_path / "x.png"))
    assert result.returncode == 1 and "no episode 9" in result.stderr


def test_a_bag_whose_recorder_was_killed_gives_the_episode_up_to_its_last_flush(tmp_path):
    write_episode(tmp_path / "bags" / "killed", Recipe(steps=60, size=(64, 64)))
    bag = tmp_path / "bags" / "killed"
    mcap = bag / "killed.mcap"
    mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * 0.6)])  # what a SIGKILL leaves
    (bag / "metadata.yaml").unlink()
    sidecar = json.loads((bag / "episode.json").read_text())
    (bag / "episode.json").write_text(json.dumps(sidecar | {"state": "recording"}))
    report = build_dataset(find_bags(tmp_path / "bags"), tmp_path / "ds", progress=False)
    entry = Dataset(tmp_path / "ds").episodes[0]
    assert report.episodes == 1 and entry["bag_state"] == "interrupted"
    assert 10 < entry["length"] < 60


def test_a_build_with_no_usable_bag_says_why_in_one_line_and_leaves_nothing(tmp_path):
    garbage = tmp_path / "bags" / "ep0"
    garbage.mkdir(parents=True)
    (garbage / "ep0_0.mcap").write_bytes(bytes(range(256)) * 20)
    with pytest.raises(DatasetError) as refused:
        build_dataset(find_bags(tmp_path / "bags"), tmp_path / "ds", progress=False)
    message = str(refused.value)
    assert "\n" not in message and str(garbage) in message and "nothing written" in message
    assert not (tmp_path / "ds").exists()


def test_an_interrupted_build_takes_back_the_episodes_it_wrote(bags, tmp_path, monkeypatch):
    import ssm_vla.data.dataset as dataset_module

    real = dataset_module.split_episodes

    def interrupted(*args, **kwargs):  # after every episode file was written, before the index
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset_module, "split_episodes", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build_dataset(find_bags(bags), tmp_path / "ds", progress=False)
    assert not (tmp_path / "ds").exists()
    monkeypatch.setattr(dataset_module, "split_episodes", real)
    assert build_dataset(find_bags(bags), tmp_path / "ds", progress=False).episodes > 0  # the retry just works
