"""Training the Farsighted-LAM: runs, checkpoints, resume, NaN stops, mismatches, figures, visualize, tokens."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess

import pytest
import torch
from cli_helpers import single_json_object, ssm_vla
from conftest import VENV_BIN
from lam_helpers import frozen_parts, single_thread
from safetensors.torch import load_file, save_file
from ssm_vla.data.dataset import Dataset, DatasetConfig, build_dataset, find_bags
from ssm_vla.lam import LamCheckpointError, LamConfigError, LamInputError
from ssm_vla.lam.checkpoint import LamRunError, open_checkpoint
from ssm_vla.lam.tokens import export_tokens
from ssm_vla.lam.train import (
    LamTrainingError,
    load_lam,
    probe_checkpoint,
    resolve_run_config,
    train_lam,
)
from ssm_vla.lam.visualize import visualize
from ssm_vla.provenance import code_revision
from synthetic_bags import Recipe, write_episode

pytestmark = pytest.mark.usefixtures(single_thread.__name__)

FIGURES = ["loss_first", "loss_last", "val_psnr_rgb", "val_psnr_rgb_copy_baseline", "val_psnr_rgb_other_z",
           "val_lpips", "val_lpips_copy_baseline", "val_depth_absrel", "codebook_perplexity", "codes_used", "tokens_per_frame", "frames", "codebook_size",
           "action_probe_r2", "action_probe_r2_translation", "action_probe_r2_rotation", "action_probe_r2_gripper",
           "action_probe_r2_train", "action_probe_ridge", "samples_per_s", "steps"]
SMALL = ["lam.optim.batch_size=4", "train.val_every=10", "train.checkpoint_every=10", "train.val_batches=2",
         "train.keep_checkpoints=0"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("lamdata")
    for i in range(4):
        write_episode(root / "bags" / f"ep{i}", Recipe(seed=i, size=(64, 64)))
    build_dataset(find_bags(root / "bags"), root / "ds", DatasetConfig(val_fraction=0.25), progress=False)
    return root / "ds"


def run(data, out, steps=20, sets=(), frozen=None, **kwargs):
    lam, train = resolve_run_config("tiny", [*SMALL, *sets], steps=steps)
    threads = torch.get_num_threads()
    try:
        return train_lam(lam, train, data, out, progress=False, frozen=frozen or frozen_parts(), **kwargs)
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return run(data, tmp_path_factory.mktemp("runs") / "straight")
    finally:
        torch.set_num_threads(threads)


def train_losses(run_dir):
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return {r["step"]: r["loss"] for r in records if r["split"] == "train"}


def test_a_short_run_writes_checkpoints_curves_and_metrics(trained):
    run_dir = trained.run_dir
    assert os.readlink(run_dir / "last") == "checkpoints/step_0000020"
    for step in ("step_0000010", "step_0000020"):
        files = {p.name for p in (run_dir / "checkpoints" / step).iterdir()}
        assert files == {"model.safetensors", "optimizer.safetensors", "optimizer.json", "rng.safetensors",
                         "config.json", "trainer.json"}
    assert (run_dir / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(train_losses(run_dir)) == list(range(1, 21))
    config = json.loads((run_dir / "last" / "config.json").read_text())
    assert config["lam"]["optim"]["total_steps"] == 20 and config["train"]["val_every"] == 10


def test_a_run_names_the_code_that_trained_it_in_its_figures_and_each_checkpoint(trained):
    assert trained.figures["code_revision"] == code_revision()
    assert json.loads((trained.run_dir / "last" / "trainer.json").read_text())["code"] == code_revision()


def test_the_figures_are_all_reported_and_finite(trained):
    figures = trained.figures
    assert set(FIGURES) <= set(figures)
    assert all(math.isfinite(figures[k]) for k in FIGURES)
    assert figures["steps"] == 20 and figures["frames"] == 3 and figures["tokens_per_frame"] == 4
    assert figures["codebook_size"] == 32 and 1 <= figures["codes_used"] <= 32
    assert figures["loss_last"] < figures["loss_first"]


def test_resuming_continues_exactly_where_a_straight_run_would_be(data, trained, tmp_path):
    out = tmp_path / "resumed"
    run(data, out, until=10)
    assert os.readlink(out / "last") == "checkpoints/step_0000010"
    run(data, out, resume=True)
    straight, resumed = train_losses(trained.run_dir), train_losses(out)
    assert resumed[20] == straight[20] and resumed[11] == straight[11]
    a = load_file(str(trained.run_dir / "checkpoints/step_0000020/optimizer.safetensors"))
    b = load_file(str(out / "checkpoints/step_0000020/optimizer.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_an_existing_run_is_not_overwritten_without_resume(data, trained):
    with pytest.raises(LamRunError, match="pass --resume"):
        run(data, trained.run_dir)


class NanAfter(torch.nn.Module):
    """LPIPS that turns NaN from its `after`-th call on (one call per training step)."""

    def __init__(self, lpips, after):
        super().__init__()
        self.lpips, self.after, self.calls = lpips, after, 0

    def forward(self, a, b):
        self.calls += 1
        out = self.lpips(a, b)
        return out * float("nan") if self.calls >= self.after else out


def test_a_nan_loss_stops_training_naming_the_term_and_keeps_the_last_good_checkpoint(data, tmp_path):
    encoder, lpips = frozen_parts()
    out = tmp_path / "nan"
    with pytest.raises(LamTrainingError, match=r"step 8: non-finite LAM loss term\(s\): lpips"):
        run(data, out, sets=["train.checkpoint_every=5", "train.val_every=100"], frozen=(encoder, NanAfter(lpips, 8)))
    assert os.readlink(out / "last") == "checkpoints/step_0000005"
    assert not (out / "checkpoints" / "step_0000008").exists()
    result = run(data, out, sets=["train.checkpoint_every=5", "train.val_every=100"], resume=True)
    assert result.figures["steps"] == 20 and sorted(train_losses(out)) == list(range(1, 21))


def test_a_checkpoint_of_another_architecture_is_refused_naming_the_field(trained):
    other, _ = resolve_run_config("tiny", ["lam.transformer.d_model=64"])
    with pytest.raises(LamCheckpointError, match="transformer.d_model: checkpoint 96, requested 64"):
        load_lam(trained.run_dir, requested=other, frozen=frozen_parts())


def test_renamed_weight_keys_are_named(trained, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(trained.checkpoint, ckpt)
    state = load_file(str(ckpt / "model.safetensors"))
    state["decoder.head.kernel"] = state.pop("decoder.head.weight")
    save_file(state, str(ckpt / "model.safetensors"))
    with pytest.raises(LamCheckpointError, match=r"missing keys \(1\): decoder.head.weight; unexpected keys \(1\): "
                                                 r"decoder.head.kernel"):
        load_lam(ckpt, frozen=frozen_parts())


def test_an_incomplete_checkpoint_names_the_missing_file(trained, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(trained.checkpoint, ckpt)
    (ckpt / "model.safetensors").unlink()
    with pytest.raises(LamRunError, match="missing model.safetensors"):
        load_lam(ckpt, frozen=frozen_parts())


def test_weights_alone_load_for_inference_but_training_cannot_resume_from_them(trained, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(trained.checkpoint, ckpt)
    for name in ("optimizer.safetensors", "optimizer.json", "rng.safetensors"):
        (ckpt / name).unlink()
    load_lam(ckpt, frozen=frozen_parts())
    with pytest.raises(LamRunError, match="missing optimizer.safetensors, optimizer.json, rng.safetensors"):
        open_checkpoint(ckpt, resumable=True)


def test_run_configs_take_presets_ablations_overrides_and_yaml_files(tmp_path):
    lam, train = resolve_run_config("tiny", ["lam.future=1", "train.val_every=7"], ablations=["no_depth"], steps=50)
    assert (lam.future, lam.depth_supervision, lam.optim.total_steps, train.val_every) == (1, False, 50, 7)
    assert lam.image_encoder.name == "efficientnet_lite0"  # the rest of the preset stays
    file = tmp_path / "run.yaml"
    file.write_text("preset: tiny\nlam:\n  stride: 2\ntrain:\n  seed: 3\n")
    lam, train = resolve_run_config(str(file), ["lam.stride=4"])
    assert (lam.stride, lam.image_size, train.seed) == (4, 64, 3)
    with pytest.raises(LamConfigError, match="unknown key"):
        resolve_run_config("tiny", ["lam.transformer.depth=3"])
    with pytest.raises(LamConfigError, match="must start with 'lam.' or 'train.'"):
        resolve_run_config("tiny", ["future=1"])


def test_visualize_draws_the_figure(trained, data, tmp_path):
    figure = visualize(trained.run_dir, data, tmp_path / "lam.png", windows=2, frozen=frozen_parts())
    assert figure.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(figure.windows) == 2 and figure.camera == "scene"
    with pytest.raises(LamRunError, match="PNG"):
        visualize(trained.run_dir, data, tmp_path / "lam.jpg", frozen=frozen_parts())


def test_tokens_are_exported_per_episode_and_step(trained, data, tmp_path):
    report = export_tokens(trained.run_dir, data, tmp_path / "tokens.safetensors", progress=False,
                           frozen=frozen_parts())
    tokens = load_file(str(tmp_path / "tokens.safetensors"))
    index = json.loads((tmp_path / "tokens.json").read_text())
    dataset = Dataset(data)
    assert len(tokens) == len(dataset) == report["episodes"]
    for entry in index["episodes"]:
        t = tokens[entry["key"]]
        assert t.shape == (entry["length"] - 9, 1, 3, 4) and t.dtype == torch.uint8  # N*K = 9 steps of future
        assert int(t.max()) < index["codebook_size"] == 32
    assert (index["future"], index["stride"], index["tokens_per_frame"], index["cameras"]) == (3, 3, 4, ["scene"])


def test_the_probe_of_a_checkpoint_is_the_probe_training_reported(trained, data):
    result = probe_checkpoint(trained.run_dir, data, progress=False, frozen=frozen_parts())
    assert result.figures() == {k: v for k, v in trained.figures.items() if k.startswith("action_probe")}


def test_lam_probe_on_the_command_line_prints_the_figures(trained, data):
    result = single_json_object(ssm_vla("lam", "probe", "--ckpt", str(trained.run_dir), "--data", str(data),
                                        "--json", timeout=240).stdout)
    assert result["ok"] is True
    assert result["action_probe_r2"] == pytest.approx(trained.figures["action_probe_r2"], abs=1e-6)
    missing = ssm_vla("lam", "probe", "--ckpt", str(trained.run_dir / "nope"), "--data", str(data), timeout=240)
    assert missing.returncode != 0 and "nope" in missing.stderr.strip().splitlines()[-1]


def test_train_lam_on_the_command_line_prints_one_json_object(data, tmp_path):
    out = tmp_path / "cli"
    args = ["train", "lam", "--config", "tiny", "--data", str(data), "--out", str(out), "--steps", "4",
            *[a for s in SMALL for a in ("--set", s)], "--set", "train.threads=1", "--json"]
    result = single_json_object(ssm_vla(*args, timeout=240).stdout)
    assert result["ok"] is True and set(FIGURES) <= set(result) and result["steps"] == 4
    assert result["checkpoint"].endswith("step_0000004")
    again = ssm_vla(*args[:-1], timeout=240)  # the run exists now: refused in one line, nothing overwritten
    assert again.returncode != 0 and "pass --resume" in again.stderr.strip().splitlines()[-1]


def test_torchrun_two_processes_train_data_parallel_on_cpu(data, tmp_path):
    """Smoke test of DDP (gloo, 2 CPU processes, 4 steps): about 10-20 s on the 2-core dev machine."""
    out = tmp_path / "ddp"
    done = subprocess.run(
        [str(VENV_BIN / "torchrun"), "--nproc_per_node=2", "--no-python", str(VENV_BIN / "ssm-vla"), "train", "lam",
         "--config", "tiny", "--data", str(data), "--out", str(out), "--steps", "4", "--no-progress",
         *[a for s in SMALL for a in ("--set", s)], "--json"],
        check=False, capture_output=True, text=True, timeout=240, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)  # rank 1 prints nothing
    assert result["world_size"] == 2 and result["steps"] == 4
    assert os.readlink(out / "last") == "checkpoints/step_0000004"


def test_frames_that_are_not_square_are_refused_before_training(tmp_path):
    write_episode(tmp_path / "bags" / "ep0", Recipe(size=(48, 64)))
    write_episode(tmp_path / "bags" / "ep1", Recipe(seed=1, size=(48, 64)))
    build_dataset(find_bags(tmp_path / "bags"), tmp_path / "ds", DatasetConfig(val_fraction=0.5), progress=False)
    with pytest.raises(LamInputError, match="48x64, not square"):
        run(tmp_path / "ds", tmp_path / "run", steps=2)
    assert not (tmp_path / "run" / "last").exists()
