"""One LAM step on WindowDataset batches: inputs and targets, metrics, ablations, bad batches, training."""

from __future__ import annotations

import time

import pytest
import torch
from lam_helpers import frozen_parts, shifted_windows, single_thread, tiny_module
from ssm_vla.lam import (
    ABLATIONS,
    LamConfigError,
    LamInputError,
    LamLossError,
    LamModule,
    build_optimizer,
    forward_batch,
    frames_from_batch,
    lam_preset,
)
from ssm_vla.lam.metrics import psnr

pytestmark = pytest.mark.usefixtures(single_thread.__name__)


def test_forward_batch_returns_the_loss_and_every_per_batch_figure():
    module = tiny_module()
    step = forward_batch(module, shifted_windows())
    assert step.loss.requires_grad and step.loss.ndim == 0
    assert {"loss", "loss_rgb_l2", "loss_lpips", "loss_depth", "loss_commitment", "psnr_rgb", "psnr_rgb_copy",
            "psnr_rgb_k1", "psnr_rgb_k3", "depth_absrel", "codebook_perplexity", "codes_used",
            "tokens_per_frame"} <= set(step.metrics)
    assert step.metrics["tokens_per_frame"] == 4 and 1 <= step.metrics["codes_used"] <= 32
    assert step.output.indices.shape == (4, 3, 4)


def test_in_eval_mode_the_decoder_is_also_scored_with_another_windows_latents():
    module = tiny_module()
    assert "psnr_rgb_other_z" not in forward_batch(module, shifted_windows()).metrics  # no cost in training
    module.eval()
    step = forward_batch(module, shifted_windows())
    frames = step.frames
    with torch.no_grad():
        current = module.encode_frames(frames.current_rgb[:, None])[:, 0]
        other = module.model.decode(current, frames.current_rgb, step.output.quantized.roll(2, 0))  # batch of 4
    expected = float(psnr(other.rgb, frames.future_rgb))
    assert step.metrics["psnr_rgb_other_z"] == pytest.approx(expected, rel=1e-5)


def test_current_frame_is_the_last_history_frame_and_targets_are_the_keyframes():
    batch = shifted_windows(history=3)
    batch["history.rgb.scene"][:, :-1] = 0  # older history frames must not be used
    frames = frames_from_batch(batch, tiny_module().config)
    assert torch.equal(frames.current_rgb, batch["history.rgb.scene"][:, -1].permute(0, 3, 1, 2).float() / 255)
    assert torch.equal(frames.future_depth, batch["future.depth.scene"])


def test_copy_baseline_is_the_psnr_of_the_current_frame_against_the_keyframes():
    batch = shifted_windows()
    batch["future.rgb.scene"] = batch["history.rgb.scene"][:, -1:].expand(-1, 3, -1, -1, -1).contiguous()
    assert forward_batch(tiny_module(), batch).metrics["psnr_rgb_copy"] == pytest.approx(100.0)


def test_frames_of_another_square_size_are_resized_and_depth_keeps_its_holes():
    batch = shifted_windows(size=128)
    batch["future.depth.scene"][:, :, :64] = 0.0
    frames = frames_from_batch(batch, tiny_module().config)
    assert frames.future_rgb.shape == (4, 3, 3, 64, 64)
    assert float(frames.future_depth[:, :, :32].abs().max()) == 0.0 and float(frames.future_depth[:, :, 32:].min()) > 0


@pytest.mark.parametrize("change, message", [
    (lambda b: b.update({"future.rgb.scene": b["future.rgb.scene"].permute(0, 1, 4, 2, 3)}), "channels-first"),
    (lambda b: b.update({"future.rgb.scene": b["future.rgb.scene"][:, :2]}), "build the WindowSpec with future=3"),
    (lambda b: b.update({"future.rgb.scene": b["future.rgb.scene"].float()}), r"must be RGB in \[0, 1\].*uint8"),
    (lambda b: b.pop("future.depth.scene"), "no future.depth.scene: depth supervision is on"),
    (lambda b: b.pop("history.rgb.scene"), "no history.rgb.scene.*camera 'scene'"),
])
def test_bad_batches_are_refused_naming_the_key_and_the_cause(change, message):
    batch = shifted_windows()
    change(batch)
    with pytest.raises(LamInputError, match=message):
        forward_batch(tiny_module(), batch)


def test_non_square_frames_are_refused_rather_than_distorted():
    batch = shifted_windows()
    batch["future.rgb.scene"] = batch["future.rgb.scene"][:, :, :, :48]
    with pytest.raises(LamInputError, match="64x48, not square"):
        forward_batch(tiny_module(), batch)


def test_frames_of_another_size_are_refused_when_resizing_is_off():
    with pytest.raises(LamInputError, match="frames are 128x128, the LAM takes 64x64.*resize_frames is off"):
        forward_batch(tiny_module({"resize_frames": False}), shifted_windows(size=128))


def test_a_feature_cache_batch_without_frames_says_the_targets_are_missing():
    batch = {"history.features.scene": torch.zeros(2, 2, 112, 4, 4), "future.features.scene": torch.zeros(2, 3, 112, 4, 4)}
    with pytest.raises(LamInputError, match="cached features for camera 'scene' but no frames"):
        forward_batch(tiny_module(), batch)


def test_cached_features_in_the_batch_are_used_instead_of_the_encoder():
    module = tiny_module()
    batch = shifted_windows()
    frames = frames_from_batch(batch, module.config)
    features = module.encode_frames(torch.cat([frames.current_rgb[:, None], frames.future_rgb], 1))
    batch.update({"history.features.scene": features[:, :1], "future.features.scene": features[:, 1:]})
    module.eval()
    with_cache = forward_batch(module, batch)
    without = forward_batch(module, {k: v for k, v in batch.items() if "features" not in k})
    assert torch.allclose(with_cache.output.rgb, without.output.rgb, atol=1e-5)


def test_nan_frames_raise_a_loss_error_naming_the_term():
    batch = shifted_windows()
    batch["future.rgb.scene"] = batch["future.rgb.scene"].float() / 255
    batch["future.rgb.scene"][0, 0, 0, 0, 0] = float("nan")
    with pytest.raises(LamLossError, match="rgb_l2"):
        forward_batch(tiny_module(), batch)


def test_encoder_that_does_not_give_the_stated_features_is_a_config_error():
    lpips = frozen_parts()[1]
    config = lam_preset("tiny", {"image_encoder": {"options": {"feature_level": "stride32"}}})
    with pytest.raises(LamConfigError, match="gives 320 channels at stride 32.*feature_dim=112, feature_stride=16"):
        LamModule(config, lpips=lpips)


@pytest.mark.parametrize("ablation", sorted(ABLATIONS))
def test_ablations_build_and_train_a_step(ablation):
    module = tiny_module(ABLATIONS[ablation])
    step = forward_batch(module, shifted_windows(future=module.config.future))
    step.loss.backward()
    if ablation == "no_depth":
        assert step.output.depth is None and "loss_depth" not in step.metrics and "depth_absrel" not in step.metrics
    else:
        assert step.output.indices.shape == (4, 1, 4)


def test_several_cameras_are_stacked_along_the_batch():
    batch = {**shifted_windows(camera="scene"), **shifted_windows(camera="wrist", seed=1)}
    step = forward_batch(tiny_module({"cameras": ["scene", "wrist"]}), batch)
    assert step.output.rgb.shape[0] == 8


def test_tiny_lam_overfits_a_handful_of_shifted_frames():
    """150 steps on 2 windows whose keyframes are shifted copies of the current frame (~8 s on one thread)."""
    module = tiny_module()
    batch = shifted_windows(batch=2)
    frames = frames_from_batch(batch, module.config)
    with torch.no_grad():  # encode once, as a feature cache would
        features = module.encode_frames(torch.cat([frames.current_rgb[:, None], frames.future_rgb], 1))
    batch.update({"history.features.scene": features[:, :1], "future.features.scene": features[:, 1:]})
    optimizer = build_optimizer(module, module.config.optim)
    start = time.monotonic()
    losses = []
    for _ in range(150):
        step = forward_batch(module, batch)
        optimizer.zero_grad()
        step.loss.backward()
        optimizer.step()
        losses.append(step.metrics["loss"] - step.metrics["loss_commitment"])
    print(f"overfit: reconstruction loss {losses[0]:.3f} -> {losses[-1]:.3f} in {time.monotonic() - start:.1f} s")
    assert losses[-1] < 0.5 * losses[0]


def test_paper_preset_runs_one_forward_backward_at_its_real_size(tmp_path):
    """SLOW (~8 s on one thread, 25 s on two contended ones): randomly initialised DINOv2 ViT-B/14-reg at
    196 px, N = 3, 32 codes x 4 tokens, a 52 M-parameter LAM."""
    from safetensors.torch import save_file
    from ssm_vla.encoders.dinov2 import build_backbone

    torch.manual_seed(0)
    weights = tmp_path / "dinov2_vitb14_reg_random.safetensors"
    save_file(build_backbone("dinov2_vitb14_reg").state_dict(), str(weights))
    config = lam_preset("paper", {"image_encoder": {"options": {"weights_path": str(weights)}}})
    module = LamModule(config, lpips=frozen_parts()[1])
    batch = shifted_windows(batch=1, size=224, step=8)  # the dataset's 224 px frames, resized to 196
    step = forward_batch(module, batch)
    step.loss.backward()
    assert step.output.rgb.shape == (1, 3, 3, 196, 196) and step.output.indices.shape == (1, 3, 4)
    assert torch.isfinite(step.loss)
    grads = [p.grad for p in module.model.encoder.parameters() if p.requires_grad]
    assert all(g is not None for g in grads)
    assert all(p.grad is None for p in module.image_encoder.parameters())  # the frozen encoder is not trained
