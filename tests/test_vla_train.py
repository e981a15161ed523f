"""Training SSM-VLA: runs, figures, bit-exact resume, NaN stops, refusals by name, the Policy API, the figure."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess

import numpy as np
import pytest
import torch
from cli_helpers import single_json_object, ssm_vla
from conftest import VENV_BIN
from lam_helpers import frozen_parts, single_thread
from safetensors.numpy import load_file as load_numpy
from safetensors.numpy import save_file as save_numpy
from safetensors.torch import load_file
from ssm_vla.vla import (
    DeploymentMismatchError,
    Frame,
    Policy,
    PolicyInputError,
    VlaCheckpointError,
    VlaTrainingError,
    load_vla,
)
from ssm_vla.robot.description import load_description
from ssm_vla.vla.checkpoint import VlaRunError
from ssm_vla.vla.data import VlaDataError
from ssm_vla.vla.visualize import visualize
from vla_helpers import SHRINK, SMALL_RUN, small_lam, small_vla, synthetic_dataset, vla_encoders

pytestmark = pytest.mark.usefixtures(single_thread.__name__)

FIGURES = ["loss_first", "loss_last", "val_action_mse", "val_action_mse_mean_baseline", "val_latent_accuracy",
           "val_latent_accuracy_majority_baseline", "val_psnr_next_rgb", "val_psnr_next_rgb_copy_baseline",
           "val_next_depth_absrel", "params_trainable", "samples_per_s", "steps", "wall_s"]
@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("vladata"))


@pytest.fixture(scope="module")
def lam(data, tmp_path_factory):
    return small_lam(data, tmp_path_factory.mktemp("lam") / "run")


run = small_vla


@pytest.fixture(scope="module")
def trained(data, lam, tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return run(data, tmp_path_factory.mktemp("vla") / "straight", lam)
    finally:
        torch.set_num_threads(threads)


def train_losses(run_dir):
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return {r["step"]: r["loss"] for r in records if r["split"] == "train"}


def test_a_short_run_writes_checkpoints_curves_metrics_and_what_deployment_must_match(trained):
    run_dir = trained.run_dir
    assert os.readlink(run_dir / "last") == "checkpoints/step_0000020"
    assert (run_dir / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(train_losses(run_dir)) == list(range(1, 21))
    config = json.loads((run_dir / "last" / "config.json").read_text())
    assert set(config) == {"vla", "train", "deployment"}
    spec = config["deployment"]
    assert spec["cameras"] == ["scene", "wrist"] and spec["camera_size"] == {"scene": [64, 64], "wrist": [64, 64]}
    assert (spec["action_space"], spec["horizon"], spec["history"], spec["control_period_s"]) == ("ee_delta@1", 10, 2, 0.1)
    assert len(spec["image_encoder_sha256"]) == 64 and spec["lam"]["codebook_id"].startswith("lam-")
    assert len(spec["normalization"]["action_mean"]) == 7


def test_the_figures_are_all_reported_and_finite(trained):
    figures = trained.figures
    assert set(FIGURES) <= set(figures)
    assert all(math.isfinite(figures[k]) for k in FIGURES)
    assert figures["steps"] == 20 and figures["kind"] == "ssm_vla" and figures["attention"] == "synergistic"
    assert 0.0 <= figures["val_latent_accuracy_majority_baseline"] <= 1.0


def test_resuming_is_bit_identical_to_a_straight_run(data, lam, trained, tmp_path):
    out = tmp_path / "resumed"
    run(data, out, lam, until=10)
    assert os.readlink(out / "last") == "checkpoints/step_0000010"
    run(data, out, lam, resume=True)
    straight, resumed = train_losses(trained.run_dir), train_losses(out)
    assert resumed == straight
    for name in ("model.safetensors", "optimizer.safetensors"):
        a = load_file(str(trained.run_dir / "checkpoints/step_0000020" / name))
        b = load_file(str(out / "checkpoints/step_0000020" / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name


class NanAfter(torch.nn.Module):
    """LPIPS that turns NaN from its `after`-th training call on (one call per step)."""

    def __init__(self, lpips, after):
        super().__init__()
        self.lpips, self.after, self.calls = lpips, after, 0

    def forward(self, a, b):
        self.calls += 1
        out = self.lpips(a, b)
        return out * float("nan") if self.calls >= self.after else out


def test_nan_in_a_batch_stops_training_before_a_checkpoint_is_written(data, lam, tmp_path):
    out = tmp_path / "nan"
    sets = ["train.checkpoint_every=5", "train.val_every=100"]
    with pytest.raises(VlaTrainingError, match=r"step 8: non-finite VLA loss term\(s\): lpips"):
        run(data, out, lam, sets=sets, lpips=NanAfter(frozen_parts()[1], 8))
    assert os.readlink(out / "last") == "checkpoints/step_0000005"
    assert not (out / "checkpoints" / "step_0000008").exists()


def test_a_checkpoint_of_another_architecture_is_refused_naming_the_field(trained, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(trained.checkpoint, ckpt)
    config = json.loads((ckpt / "config.json").read_text())
    config["vla"]["trunk"]["layers"] = 3
    (ckpt / "config.json").write_text(json.dumps(config))
    with pytest.raises(VlaCheckpointError, match="state dict does not fit the model: missing keys"):
        load_vla(ckpt)
    from ssm_vla.vla import VlaModel, vla_config_from_mapping

    saved = vla_config_from_mapping(json.loads((trained.checkpoint / "config.json").read_text())["vla"])
    model, spec, _ = load_vla(trained.run_dir)
    other = VlaModel(vla_config_from_mapping({**config["vla"]}), spec.normalization)
    with pytest.raises(VlaCheckpointError, match="trunk.layers: checkpoint 2, requested 3"):
        other.load_checkpoint_state(model.state_dict(), saved_config=saved)


def test_a_deployment_that_does_not_fit_the_checkpoint_is_refused_naming_each_field(trained):
    with pytest.raises(DeploymentMismatchError, match=r"camera_size: checkpoint .*\(64, 64\).* expected .*\(128, 128\)"):
        Policy.load(trained.run_dir, expected={"camera_size": {"scene": [128, 128], "wrist": [128, 128]}},
                    image_encoder=vla_encoders()[0], language_encoder=vla_encoders()[1])
    with pytest.raises(DeploymentMismatchError, match="horizon: checkpoint 10, expected 20.*action_space"):
        Policy.load(trained.run_dir, expected={"horizon": 20, "action_space": "joint_absolute@1"},
                    image_encoder=vla_encoders()[0], language_encoder=vla_encoders()[1])


def test_an_image_encoder_with_other_weights_is_refused(trained):
    from ssm_vla.encoders import build_image_encoder

    other = build_image_encoder("efficientnet_lite0")
    with torch.no_grad():
        next(other.parameters()).add_(1.0)
    with pytest.raises(DeploymentMismatchError, match="image_encoder_sha256"):
        Policy.load(trained.run_dir, image_encoder=other, language_encoder=vla_encoders()[1])


def frame(stamp: int, size: int = 64, seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed + stamp)
    return Frame(stamp, {c: rng.integers(0, 256, (size, size, 3), dtype=np.uint8) for c in ("scene", "wrist")},
                 rng.normal(0, 0.1, 7))


def loaded(run_dir) -> Policy:
    image, language = vla_encoders()
    return Policy.load(run_dir, image_encoder=image, language_encoder=language)


def test_the_gripper_column_stays_within_the_grippers_range_whatever_the_model_says(trained):
    # A regressed "closed" comes out a hair below 0, and the executor refuses a whole chunk for it.
    policy = loaded(trained.run_dir)
    for push in (-20.0, 20.0):  # noise far out on either side drives the opening past both ends
        actions = policy.infer([frame(0), frame(1)], "lift the blue block", noise=torch.full((1, 10, 7), push)).actions
        assert np.all((actions[:, 6] >= 0.0) & (actions[:, 6] <= load_description().gripper_max_opening))


def test_the_policy_gives_a_denormalised_chunk_plan_frame_and_timings(trained):
    policy = loaded(trained.run_dir)
    result = policy.infer([frame(0), frame(1)], "lift the blue block", predict_frame=True)
    assert result.actions.shape == (10, 7) and np.all(np.isfinite(result.actions))
    assert result.action_space == "ee_delta@1" and result.stamp_ns == 1
    assert result.tokens.shape == (3, 4) and np.all((result.token_probs > 0) & (result.token_probs <= 1))
    assert result.frame_rgb.shape == (32, 32, 3) and result.frame_rgb.dtype == np.uint8
    assert result.frame_depth.shape == (32, 32) and np.all(result.frame_depth > 0)
    assert {"encode", "trunk", "head", "total"} <= set(result.timings_ms)
    mean = np.asarray(policy.spec.normalization.action_mean)
    std = np.asarray(policy.spec.normalization.action_std)
    noise = torch.zeros(1, 10, 7)
    again = policy.infer([frame(0), frame(1)], "lift the blue block", noise=noise).actions
    # the same normalised chunk de-normalised by the dataset's statistics: columns live on their own scales
    assert np.all(np.abs(again - mean) < 50 * np.maximum(std, 1e-6) + 1e-6)


def test_each_frame_is_encoded_once(trained):
    policy = loaded(trained.run_dir)
    frames = [frame(i) for i in range(4)]
    policy.infer(frames[:1], "lift the blue block")
    assert policy.encoded_frames == 2  # one per camera; the missing history repeats it
    policy.infer(frames[:2], "lift the blue block")
    policy.infer(frames[1:3], "lift the blue block")
    assert policy.encoded_frames == 6
    policy.reset()
    policy.infer(frames[2:4], "lift the blue block")
    assert policy.encoded_frames == 10  # reset forgets: both frames encoded again


def test_the_policy_refuses_observations_it_cannot_act_on(trained):
    policy = loaded(trained.run_dir)
    bad = frame(0)
    with pytest.raises(PolicyInputError, match="no image of camera 'wrist'"):
        policy.infer([Frame(0, {"scene": bad.rgb["scene"]}, bad.proprio)], "lift")
    with pytest.raises(PolicyInputError, match="camera 'scene': image is 32x32, the policy was trained on 64x64"):
        policy.infer([frame(0, size=32)], "lift")
    with pytest.raises(PolicyInputError, match="proprio has NaN"):
        policy.infer([Frame(0, bad.rgb, np.full(7, np.nan))], "lift")
    with pytest.raises(PolicyInputError, match="no instruction"):
        policy.infer([bad], "  ")
    with pytest.raises(PolicyInputError, match="tokens"):
        policy.infer([bad], "lift " * 400)


def test_lam_tokens_are_exported_once_per_lam_checkpoint_and_reused(trained, data):
    exports = list((data / "lam_tokens").glob("*.safetensors"))
    assert len(exports) == 1 and exports[0].with_suffix(".json").exists()
    assert json.loads((trained.run_dir / "last" / "config.json").read_text())["deployment"]["lam"]["tokens"] == str(exports[0])


@pytest.fixture(scope="module")
def grouped(data, lam, tmp_path_factory):
    """A short run with the translation and rotation columns scaled per group."""
    return run(data, tmp_path_factory.mktemp("vla") / "grouped", lam, steps=2,
               sets=["vla.action.normalization=per_group"])


def test_per_group_normalization_scales_translation_and_rotation_by_one_std_each(trained, grouped):
    result = grouped
    column = json.loads((trained.run_dir / "last" / "config.json").read_text())["deployment"]["normalization"]
    grouped = json.loads((result.run_dir / "last" / "config.json").read_text())["deployment"]["normalization"]
    rms = [float(np.sqrt(np.mean(np.square(column["action_std"][i:i + 3])))) for i in (0, 3)]
    assert grouped["action_std"] == pytest.approx([rms[0]] * 3 + [rms[1]] * 3 + column["action_std"][6:])
    assert grouped["action_mean"] == column["action_mean"]
    _, spec, _ = load_vla(result.run_dir)  # the policy denormalises with what it was trained with
    assert spec.normalization.action_std == pytest.approx(tuple(grouped["action_std"]))


def test_figures_are_in_the_datasets_per_column_units_whatever_the_models_normalization(trained, grouped):
    assert grouped.figures["val_action_mse_mean_baseline"] == pytest.approx(
        trained.figures["val_action_mse_mean_baseline"], rel=1e-5)


def test_the_act_baseline_trains_on_the_same_data_and_loads_as_a_policy(data, tmp_path):
    result = run(data, tmp_path / "act", steps=4, preset="baseline_act")
    assert result.figures["val_latent_accuracy"] is None and math.isfinite(result.figures["val_action_mse"])
    policy = loaded(result.run_dir)
    assert policy.infer([frame(0)], "lift the blue block").tokens is None


def test_a_lam_of_another_frame_count_is_refused_before_anything_is_written(data, lam, tmp_path):
    with pytest.raises(VlaDataError, match="the LAM's future is 3 but vla.latent.future is 1.*N = 1"):
        run(data, tmp_path / "one", lam, ablations=["lam_one_frame"])
    assert not (tmp_path / "one").exists()


def test_a_missing_lam_run_is_refused_naming_it(data, tmp_path):
    with pytest.raises(VlaDataError, match="--lam .*nowhere.*no such run"):
        run(data, tmp_path / "x", tmp_path / "nowhere")
    with pytest.raises(Exception, match="--lam"):
        run(data, tmp_path / "y", None)


def copy_dataset(data, out):
    shutil.copytree(data, out, ignore=shutil.ignore_patterns("features", "lam_tokens"))
    return out


def test_a_dataset_without_depth_is_refused_when_depth_is_supervised(data, lam, tmp_path):
    ds = copy_dataset(data, tmp_path / "nodepth")
    for file in (ds / "episodes").glob("*.safetensors"):
        arrays = load_numpy(str(file))
        arrays = {k: (np.zeros_like(v) if k.startswith("depth_mm.") else v) for k, v in arrays.items()}
        save_numpy(arrays, str(file))
    with pytest.raises(VlaDataError, match="episode_00000.safetensors: no depth for camera 'scene'.*no_depth"):
        run(ds, tmp_path / "run", lam)
    assert not (tmp_path / "run").exists()


def test_an_instruction_longer_than_the_text_encoder_takes_is_refused(data, lam, tmp_path):
    ds = copy_dataset(data, tmp_path / "long")
    index = json.loads((ds / "dataset.json").read_text())
    index["episodes"][1]["instructions"][0][1] = "lift the blue block " * 80
    (ds / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(VlaDataError, match=r"dataset.json: the instruction .* has \d+ tokens.*at most 256"):
        run(ds, tmp_path / "run", lam)
    assert not (tmp_path / "run").exists()


def test_visualize_draws_the_latent_figure_the_frame_and_the_chunk(trained, data, lam, tmp_path):
    figure = visualize(trained.run_dir, data, tmp_path / "vla.png", lam=lam,
                       frozen=(*vla_encoders(), frozen_parts()[1]))
    assert figure.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert figure.latent_accuracy is not None and math.isfinite(figure.action_mse)
    with pytest.raises(VlaRunError, match="PNG"):
        visualize(trained.run_dir, data, tmp_path / "vla.jpg", lam=lam)


def test_an_existing_run_is_not_overwritten_without_resume(data, lam, trained):
    with pytest.raises(VlaRunError, match="pass --resume"):
        run(data, trained.run_dir, lam)


def test_train_vla_on_the_command_line_prints_one_json_object(data, lam, tmp_path):
    out = tmp_path / "cli"
    args = ["train", "vla", "--config", "tiny", "--data", str(data), "--lam", str(lam), "--out", str(out),
            "--steps", "2", *[a for s in [*SMALL_RUN, *SHRINK] for a in ("--set", s)], "--set", "train.threads=1", "--json"]
    result = single_json_object(ssm_vla(*args, timeout=300).stdout)
    assert result["ok"] is True and set(FIGURES) <= set(result) and result["steps"] == 2
    bad = ssm_vla(*args[:-1], "--ablation", "lam_one_frame", timeout=300)  # --out exists too: the LAM check is first
    assert bad.returncode != 0


def test_bad_input_on_the_command_line_is_one_line_and_exit_2(data, tmp_path):
    out = tmp_path / "bad"
    done = ssm_vla("train", "vla", "--config", "tiny", "--data", str(data), "--lam", str(tmp_path / "nolam"),
                   "--out", str(out), "--steps", "2", "--set", "train.threads=1", timeout=300)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("ssm-vla train: error: --lam") and "nolam" in last
    assert not out.exists()


def test_torchrun_two_processes_train_data_parallel_on_cpu(data, lam, tmp_path):
    """Smoke test of DDP (gloo, 2 CPU processes, 2 steps), after the single-process tests built the caches."""
    out = tmp_path / "ddp"
    done = subprocess.run(
        [str(VENV_BIN / "torchrun"), "--nproc_per_node=2", "--no-python", str(VENV_BIN / "ssm-vla"), "train", "vla",
         "--config", "tiny", "--data", str(data), "--lam", str(lam), "--out", str(out), "--steps", "2",
         "--no-progress", *[a for s in [*SMALL_RUN, *SHRINK] for a in ("--set", s)], "--json"],
        check=False, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)  # rank 1 prints nothing
    assert result["world_size"] == 2 and result["steps"] == 2
    assert os.readlink(out / "last") == "checkpoints/step_0000002"


def test_validate_reports_the_training_figures_of_a_checkpoint_on_every_window(trained, data):
    from ssm_vla.vla.train import validate_checkpoint

    figures = validate_checkpoint(trained.run_dir, data, progress=False, encoders=vla_encoders(),
                                  lpips=frozen_parts()[1])
    assert figures["windows"] == trained.figures["val_windows"] and figures["step"] == 20
    for key in ("val_action_mse", "val_action_mse_zero_noise", "val_action_mse_zero_noise_drz",
                "val_action_mse_zero_noise_translation", "val_action_mse_mean_baseline", "val_latent_accuracy",
                "val_latent_accuracy_majority_baseline", "val_psnr_next_rgb", "val_psnr_next_rgb_copy",
                "val_psnr_next_rgb_motion_q1", "val_psnr_next_rgb_copy_motion_q4"):
        assert math.isfinite(figures[key]), key
    assert 0.0 <= figures["val_psnr_next_rgb_beats_copy_fraction"] <= 1.0


def test_the_visualcot_frame_is_scored_per_quartile_of_scene_motion():
    from ssm_vla.vla.train import motion_quartile_figures

    copied = torch.tensor([1e-4, 2e-4, 1e-3, 2e-3, 4e-3, 5e-3, 1e-2, 2e-2])  # two windows per quartile
    predicted = torch.where(copied < 1e-3, copied * 10, copied / 10)  # worse when still, better when moving
    figures = motion_quartile_figures(torch.stack([predicted, copied], 1))
    assert figures["psnr_next_rgb_beats_copy_fraction"] == 0.75
    assert figures["psnr_next_rgb_copy_motion_q1"] == pytest.approx((40 + 10 * math.log10(5000)) / 2, abs=1e-4)
    assert figures["psnr_next_rgb_motion_q1"] == pytest.approx(figures["psnr_next_rgb_copy_motion_q1"] - 10, abs=1e-4)
    assert figures["psnr_next_rgb_motion_q4"] == pytest.approx(figures["psnr_next_rgb_copy_motion_q4"] + 10, abs=1e-4)
