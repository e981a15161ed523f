"""The SSM-VLA network and its training step: shapes, stages, ablations, the baseline, overfitting, configs."""

from __future__ import annotations

import pytest
import torch
from lam_helpers import frozen_parts, single_thread
from ssm_vla.vla import (
    ABLATIONS,
    NormStats,
    VlaConfigError,
    VlaInputError,
    VlaModel,
    VlaModule,
    vla_preset,
)
from ssm_vla.training.optim import OptimConfig, build_optimizer, build_scheduler
from ssm_vla.vla.model import trainable_parameters
from vla_helpers import small_config, synthetic_batch

pytestmark = pytest.mark.usefixtures(single_thread.__name__)
STATS = NormStats.identity(7, 7)


def module(config, seed: int = 0) -> VlaModule:
    torch.manual_seed(seed)
    return VlaModule(config, STATS, lpips=frozen_parts()[1])


def test_the_tiny_preset_produces_every_stage_in_its_shape():
    config = vla_preset("tiny")
    model = VlaModel(config, STATS).eval()
    batch = synthetic_batch(config, batch=2)
    with torch.no_grad():
        states = model.trunk_states(batch["features"], batch["language"], batch["proprio"])
        assert states.vision.shape == (2, 16, 192) and states.latent.shape == (2, 3, 4, 192)
        assert model.latent_logits(states).shape == (2, 3, 4, 32)
        frame = model.decode_frame(states, torch.rand(2, 3, 64, 64))
        assert frame.rgb.shape == (2, 3, 64, 64) and frame.depth.shape == (2, 64, 64) and bool((frame.depth > 0).all())
        assert model.sample_actions(states).shape == (2, 10, 7)
    assert model.layout.context == 2 * 2 * 16 + 2  # cameras x history x 4x4 tokens + language + state


def test_the_visual_cot_decoder_starts_by_copying_the_current_frame():
    model = VlaModel(vla_preset("tiny"), STATS).eval()
    batch = synthetic_batch(model.config, batch=2)
    current = torch.rand(2, 3, 64, 64) * 0.9 + 0.05
    with torch.no_grad():
        states = model.trunk_states(batch["features"], batch["language"], batch["proprio"])
        rgb = model.decode_frame(states, current).rgb
    assert float((rgb - current).abs().max()) < 0.05


def test_the_denoising_loop_runs_the_head_only():
    model = VlaModel(small_config(), STATS).eval()
    batch = synthetic_batch(model.config, batch=1)
    calls = {"trunk": 0, "head": 0}
    model.trunk.register_forward_hook(lambda *_: calls.__setitem__("trunk", calls["trunk"] + 1))
    model.flow_head.register_forward_hook(lambda *_: calls.__setitem__("head", calls["head"] + 1))
    with torch.no_grad():
        model.sample_actions(model.trunk_states(batch["features"], batch["language"], batch["proprio"]))
    assert calls == {"trunk": 1, "head": 10}


def test_the_ablations_remove_what_they_name():
    no_lam = VlaModel(vla_preset("tiny", ABLATIONS["no_lam"]), STATS)
    assert no_lam.layout.latent_frames == 0 and not hasattr(no_lam, "latent_head")
    assert VlaModel(vla_preset("tiny", ABLATIONS["lam_one_frame"]), STATS).layout.latent_frames == 1
    assert vla_preset("tiny", ABLATIONS["causal"]).attention == "causal"
    no_depth = VlaModel(vla_preset("tiny", ABLATIONS["no_depth"]), STATS)
    assert no_depth.frame_decoder.channels == 3


def test_the_act_baseline_reads_the_same_tokens_without_visual_cot_or_plan():
    config = vla_preset("baseline_act")
    model = VlaModel(config, STATS)
    assert model.layout.vision == 0 and model.layout.latent_frames == 0 and model.layout.action == 10
    assert model.layout.context == VlaModel(vla_preset("tiny"), STATS).layout.context
    step = module(small_config("baseline_act"))(synthetic_batch(small_config("baseline_act")))
    assert set(step.metrics) == {"loss", "loss_action"} and step.frame is None


def test_a_training_step_reports_every_term_and_reaches_every_trained_part():
    m = module(small_config())
    step = m(synthetic_batch(m.config))
    step.loss.backward()
    assert {"loss_action", "loss_latent", "loss_vision", "loss_lpips", "loss_depth", "latent_accuracy",
            "psnr_next_rgb", "psnr_next_rgb_copy", "next_depth_absrel"} <= set(step.metrics)
    unreached = [n for n, p in m.model.named_parameters() if p.grad is None]
    assert unreached == []
    assert all(p.grad is None for p in m.lpips.parameters())


def test_windows_without_latent_targets_still_train_the_action_and_the_frame():
    m = module(small_config())
    batch = synthetic_batch(m.config)
    batch["latent_valid"][:] = False
    step = m(batch)
    assert step.metrics["loss_latent"] == 0.0 and step.metrics["loss_action"] > 0 and step.metrics["loss_vision"] > 0


def test_a_small_model_overfits_a_handful_of_windows():
    """About 15 s on one thread: 8 windows, 400 steps of the real optimiser and schedule."""
    m = module(small_config(overrides={"vision": {"enabled": False}}))
    batch = synthetic_batch(m.config, batch=8, seed=3)
    config = OptimConfig(lr=3e-3, weight_decay=1e-4, total_steps=400)
    opt = build_optimizer(m.model, config)
    schedule = build_scheduler(opt, config)
    first = None
    for _ in range(config.total_steps):
        step = m(batch)
        first = first or step.metrics
        opt.zero_grad()
        step.loss.backward()
        opt.step()
        schedule.step()
    m.eval()
    with torch.no_grad():
        step = m(batch)
        chunk = m.model.sample_actions(step.states, torch.randn(8, 10, 7, generator=torch.Generator().manual_seed(0)))
    mse = float((chunk - batch["actions"]).pow(2).mean())
    print(f"overfit: chunk MSE {mse:.4f}, flow loss {first['loss_action']:.3f} -> {step.metrics['loss_action']:.3f}")
    assert step.metrics["latent_accuracy"] == 1.0 and first["latent_accuracy"] < 0.2
    assert mse < 0.05, f"sampled chunk MSE {mse:.3f} (targets have variance 1)"
    # The flow loss keeps a floor (near t = 0 the velocity is a steep function of x_t): the chunk is the test.
    assert step.metrics["loss_action"] < 0.25 * first["loss_action"]


def test_the_act_baseline_overfits_a_handful_of_windows():
    m = module(small_config("baseline_act"))
    batch = synthetic_batch(m.config, batch=8, seed=3)
    opt = torch.optim.AdamW(m.model.parameters(), lr=2e-3)
    for _ in range(150):
        step = m(batch)
        opt.zero_grad()
        step.loss.backward()
        opt.step()
    assert step.metrics["loss_action"] < 0.05  # L1 on targets of unit variance


def test_nan_in_a_batch_is_a_loss_error_naming_the_term():
    from ssm_vla.training.errors import LossError

    m = module(small_config())
    batch = synthetic_batch(m.config)
    batch["actions"][0, 0, 0] = float("nan")
    with pytest.raises(LossError, match="non-finite VLA loss term.*action"):
        m(batch)


def test_a_batch_of_the_wrong_shape_is_refused_naming_the_tensor():
    m = module(small_config())
    batch = synthetic_batch(m.config)
    batch["features"] = batch["features"][:, :1]
    with pytest.raises(VlaInputError, match=r"batch features: expected \(B, 2, 2, 112, 4, 4\)"):
        m(batch)


def test_the_paper_preset_runs_one_forward_backward_at_its_real_size():
    """SLOW (~10 s on one thread): the 24-layer d-384 trunk over 8x8 DINOv2 ViT-B tokens per camera frame."""
    config = vla_preset("paper")
    m = module(config)
    assert trainable_parameters(m.model) > 40_000_000
    step = m(synthetic_batch(config, batch=1, size=224))
    step.loss.backward()
    assert torch.isfinite(step.loss) and step.frame.rgb.shape == (1, 3, 112, 112)


def test_configs_refuse_what_cannot_work_naming_the_field():
    with pytest.raises(VlaConfigError, match="trunk.d_model 100 is not divisible by trunk.heads 6"):
        vla_preset("tiny", {"trunk": {"d_model": 100}})
    with pytest.raises(VlaConfigError, match="vision.camera 'top' is not among inputs.cameras"):
        vla_preset("tiny", {"vision": {"camera": "top"}})
    with pytest.raises(VlaConfigError, match="unknown key"):
        vla_preset("tiny", {"trunk": {"depth": 3}})
    with pytest.raises(VlaConfigError, match="unknown VLA preset 'huge'"):
        vla_preset("huge")
    with pytest.raises(VlaConfigError, match="kind 'act'.*action.queries 4 must equal action.horizon 10"):
        vla_preset("baseline_act", {"action": {"queries": 4}})


def test_a_normalization_other_than_per_column_or_per_group_is_refused_naming_the_field():
    with pytest.raises(VlaConfigError, match="action.normalization must be one of per_column, per_group.*'quantile'"):
        vla_preset("tiny", {"action": {"normalization": "quantile"}})


def test_group_normalization_gives_each_group_the_rms_of_its_columns_stds():
    stats = NormStats((0.0,), (1.0,), (1.0, 2.0, 3.0), (3.0, 4.0, 0.5))
    grouped = stats.with_group_action_std([[0, 1]])
    assert grouped.action_std == pytest.approx((12.5 ** 0.5, 12.5 ** 0.5, 0.5))  # sqrt((9 + 16) / 2); col 2 alone
    assert sum(s * s for s in grouped.action_std[:2]) == pytest.approx(3.0 ** 2 + 4.0 ** 2)  # same total variance
    assert (grouped.action_mean, grouped.proprio_std) == (stats.action_mean, stats.proprio_std)


def test_the_pseudo_depth_target_is_the_monocular_estimate_aligned_to_the_sparse_points():
    m = module(small_config(overrides={"vision": {"depth_target": "pseudo"}}))
    batch = synthetic_batch(m.config, size=32)
    metric = batch.pop("next_depth")
    batch["next_depth_mono"] = (metric - 0.2) / 3.0  # an estimate of unknown scale and shift
    sparse = torch.zeros_like(metric)
    sparse[:, ::5, ::5] = metric[:, ::5, ::5]
    batch["next_depth_sparse"] = sparse
    step = m(batch)
    assert torch.allclose(step.inputs.next_depth, metric, atol=1e-4)
    assert "loss_depth" in step.metrics
    del batch["next_depth_sparse"]
    with pytest.raises(VlaInputError, match="next_depth_sparse"):
        m(batch)


def test_the_cross_attention_head_condition_trains_every_part():
    m = module(small_config(overrides={"action": {"head_condition": "adaln+cross"}}))
    step = m(synthetic_batch(m.config))
    step.loss.backward()
    assert [n for n, p in m.model.named_parameters() if p.grad is None] == []
    assert any("cross_q" in n for n, _ in m.model.named_parameters())
    with pytest.raises(VlaConfigError, match="action.head_condition must be"):
        small_config(overrides={"action": {"head_condition": "film"}})
