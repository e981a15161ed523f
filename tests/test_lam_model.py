"""Farsighted-LAM model: shapes, the block-causal encoder, a decoder blind to the future, checkpoint checks."""

from __future__ import annotations

import inspect

import pytest
import torch
from lam_helpers import single_thread, tiny_config
from ssm_vla.config import to_mapping
from ssm_vla.lam import (
    LamCheckpointError,
    LamConfigError,
    LamDecoder,
    LamInputError,
    LatentActionModel,
    encoder_attention_mask,
)

pytestmark = pytest.mark.usefixtures(single_thread.__name__)


def _inputs(cfg, batch=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    c, h = cfg.image_encoder.feature_dim, cfg.feature_grid
    features = torch.randn(batch, cfg.frames, c, h, h, generator=g)
    rgb = torch.rand(batch, 3, cfg.image_size, cfg.image_size, generator=g)
    return features, rgb


def _model(overrides=None, seed=0):
    torch.manual_seed(seed)
    return LatentActionModel(tiny_config(overrides)).eval()


def test_output_shapes_follow_the_config():
    model = _model()
    cfg = model.config
    features, rgb = _inputs(cfg)
    out = model(features, rgb)
    n, t, s = cfg.future, cfg.tokens_per_frame, cfg.image_size
    assert out.indices.shape == (2, n, t) and out.indices.dtype == torch.int64
    assert out.latents.shape == out.quantized.shape == (2, n, t, cfg.quantizer.code_dim)
    assert out.rgb.shape == (2, n, 3, s, s) and out.depth.shape == (2, n, s, s)
    assert float(out.rgb.detach().min()) > 0 and float(out.rgb.detach().max()) < 1
    assert float(out.depth.detach().min()) > 0


def test_mask_lets_frame_j_see_frames_up_to_j_and_query_k_frames_up_to_k_and_its_own_tokens():
    # 3 frames x 2 spatial tokens, then 2 queries x 2 tokens; True = blocked.
    allowed = ~encoder_attention_mask(frames=3, spatial=2, queries=2, tokens=2)
    def f(j):  # frame j's tokens
        return slice(2 * j, 2 * j + 2)

    def q(k):  # query k's tokens
        return slice(6 + 2 * (k - 1), 6 + 2 * k)

    assert allowed[f(1), f(0)].all() and allowed[f(1), f(1)].all() and not allowed[f(1), f(2)].any()
    assert not allowed[f(2), 6:].any()  # frames never read queries
    assert allowed[q(1), :4].all() and not allowed[q(1), f(2)].any()
    assert allowed[q(2), :6].all()
    assert allowed[q(2), q(2)].all() and not allowed[q(2), q(1)].any()


@pytest.mark.parametrize("frame", [1, 2, 3])
def test_perturbing_keyframe_m_leaves_latents_before_m_unchanged_and_changes_latent_m(frame):
    model = _model()
    features, _ = _inputs(model.config)
    perturbed = features.clone()
    perturbed[:, frame] += torch.randn_like(perturbed[:, frame])
    with torch.no_grad():
        a, b = model.encoder(features), model.encoder(perturbed)
    assert torch.equal(a[:, : frame - 1], b[:, : frame - 1])  # latents k = 1..m-1 read frames 0..k only
    assert not torch.allclose(a[:, frame - 1], b[:, frame - 1])  # latent m reads frame m


def test_decoder_signature_takes_only_the_current_frame_and_one_latent():
    assert list(inspect.signature(LamDecoder.forward).parameters) == [
        "self", "current_features", "current_rgb", "latent"]


def test_future_frames_reach_the_prediction_only_through_the_latent():
    model = _model()
    features, rgb = _inputs(model.config)
    changed = features.clone()
    changed[:, 1:] = torch.randn_like(changed[:, 1:])  # new future keyframes, same current frame
    with torch.no_grad():
        out = model(changed, rgb)
        redecoded = model.decode(features[:, 0], rgb, out.quantized)  # old inputs, new z
    assert torch.equal(out.rgb, redecoded.rgb) and torch.equal(out.depth, redecoded.depth)


def test_with_the_latent_fixed_the_decoder_output_is_fixed():
    model = _model()
    features, rgb = _inputs(model.config)
    with torch.no_grad():
        out = model(features, rgb)
        again = model.decode_tokens(features[:, 0], rgb, out.indices)
    assert torch.allclose(out.rgb, again.rgb, atol=1e-6)


def test_reconstruction_gradients_reach_the_encoder_through_the_quantiser():
    model = _model().train()
    features, rgb = _inputs(model.config)
    out = model(features, rgb)
    (out.rgb.mean() + out.depth.mean()).backward()  # no commitment loss: only the straight-through path
    for name in ("input_proj.weight", "queries", "to_code.weight"):
        grad = dict(model.encoder.named_parameters())[name].grad
        assert grad is not None and float(grad.abs().sum()) > 0, name


def test_without_depth_supervision_there_is_no_depth_head():
    model = _model({"depth_supervision": False})
    features, rgb = _inputs(model.config)
    out = model(features, rgb)
    assert out.depth is None and model.decoder.out_channels == 3


def test_one_frame_ablation_encodes_one_latent():
    model = _model({"future": 1})
    features, rgb = _inputs(model.config)
    assert model(features, rgb).indices.shape == (2, 1, 4)


@pytest.mark.parametrize("bad, message", [
    (lambda f: f[:, :3], "expected 4 frames"),
    (lambda f: f[:, :, :100], "expected 112 feature channels"),
    (lambda f: f[..., :3, :3], "expected a 4x4 feature grid.*encode frames at 64 px"),
])
def test_features_of_the_wrong_shape_are_refused_naming_what_was_expected(bad, message):
    model = _model()
    features, rgb = _inputs(model.config)
    with pytest.raises(LamInputError, match=message):
        model(bad(features), rgb)


@pytest.mark.parametrize("rgb, message", [
    (torch.rand(2, 3, 32, 32), "expected 64x64 images"),
    (torch.rand(2, 64, 64, 3), "channels-last"),
])
def test_current_frame_of_the_wrong_size_or_layout_is_refused(rgb, message):
    model = _model()
    features, _ = _inputs(model.config)
    with pytest.raises(LamInputError, match=message):
        model(features, rgb)


def test_checkpoint_state_loads_into_a_model_of_the_same_config():
    a, b = _model(seed=0), _model(seed=1)
    b.load_checkpoint_state(a.state_dict(), saved_config=to_mapping(a.config))
    features, rgb = _inputs(a.config)
    with torch.no_grad():
        assert torch.equal(a(features, rgb).rgb, b(features, rgb).rgb)


def test_checkpoint_of_another_config_is_refused_naming_the_fields():
    saved = _model({"transformer": {"d_model": 64}, "quantizer": {"codebook_size": 16}})
    with pytest.raises(LamCheckpointError, match="config does not match.*transformer.d_model: checkpoint 64, "
                                                 "requested 96.*quantizer.codebook_size: checkpoint 16, requested 32"):
        _model().load_checkpoint_state(saved.state_dict(), saved_config=saved.config)


def test_state_dict_with_wrong_shapes_missing_and_extra_keys_names_them():
    state = _model({"quantizer": {"code_dim": 8}}).state_dict()
    state.pop("decoder.head.bias")
    state["encoder.renamed"] = torch.zeros(1)
    with pytest.raises(LamCheckpointError) as info:
        _model().load_checkpoint_state(state, where="ckpt.safetensors")
    message = str(info.value)
    assert message.startswith("ckpt.safetensors: state dict does not fit the model")
    assert "missing keys (1): decoder.head.bias" in message and "unexpected keys (1): encoder.renamed" in message
    assert "quantizer.codebook: file (32, 8) vs model (32, 16)" in message


def test_a_residual_decoder_with_a_silent_head_copies_the_current_frame():
    model = _model({"transformer": {"decoder_residual": True}})
    with torch.no_grad():
        model.decoder.head.weight.zero_()
        model.decoder.head.bias.zero_()
    features, rgb = _inputs(model.config)
    rgb = rgb.clamp(0.01, 0.99)
    with torch.no_grad():
        out = model(features, rgb)
    for k in range(model.config.future):  # z only has to explain what changes
        torch.testing.assert_close(out.rgb[:, k], rgb, atol=1e-5, rtol=0)


def test_a_residual_decoder_needs_the_current_pixels():
    with pytest.raises(LamConfigError, match="decoder_residual needs"):
        tiny_config({"transformer": {"decoder_residual": True, "decoder_pixel_input": False}})


@pytest.mark.parametrize("frame", [1, 2, 3])
def test_with_frame_differences_keyframe_m_still_reaches_only_latents_m_and_later(frame):
    model = _model({"transformer": {"encoder_frame_difference": True}})
    features, _ = _inputs(model.config)
    perturbed = features.clone()
    perturbed[:, frame] += torch.randn_like(perturbed[:, frame])
    with torch.no_grad():
        a, b = model.encoder(features), model.encoder(perturbed)
    assert torch.equal(a[:, : frame - 1], b[:, : frame - 1])
    assert not torch.allclose(a[:, frame - 1], b[:, frame - 1])


def test_frame_differences_are_an_input_the_plain_encoder_does_not_have():
    plain = _model({"transformer": {"encoder_frame_difference": False}})
    with_diff = _model({"transformer": {"encoder_frame_difference": True}})
    extra = set(with_diff.state_dict()) - set(plain.state_dict())
    assert extra == {"encoder.difference_norm.weight", "encoder.difference_norm.bias",
                     "encoder.difference_proj.weight", "encoder.difference_proj.bias"}


def test_a_latent_added_to_every_decoder_token_changes_every_patch():
    model = _model({"transformer": {"decoder_latent_add": True}})
    features, rgb = _inputs(model.config)
    cfg = model.config
    z = torch.randn(2, cfg.tokens_per_frame, cfg.quantizer.code_dim)
    with torch.no_grad():
        model.decoder.latent_add.weight.mul_(100.0)  # make the direct path dominate
        a = model.decoder(features[:, 0], rgb, z).rgb
        b = model.decoder(features[:, 0], rgb, z + 1.0).rgb
    p = cfg.decoder_patch
    changed = (a - b).abs().reshape(2, 3, cfg.decoder_grid, p, cfg.decoder_grid, p).amax(dim=(1, 3, 5))
    assert bool((changed > 0).all())  # every decoder patch of every image moved with z
