"""The SSM-VLA attention mask: the paper's blocks, one by one, and no information where the mask forbids it."""

from __future__ import annotations

import pytest
import torch
from lam_helpers import single_thread
from ssm_vla.vla import NormStats, TokenLayout, VlaModel, attention_mask, vla_preset

pytestmark = pytest.mark.usefixtures(single_thread.__name__)

LAYOUT = TokenLayout(context=5, vision=3, latent_frames=3, latent_tokens=2, action=2)


def allowed(layout: TokenLayout, rows: str, cols: str, kind: str = "synergistic") -> torch.Tensor:
    mask = attention_mask(layout, kind)
    return ~mask[layout.slice(rows), layout.slice(cols)]


def test_the_core_context_is_bidirectional_and_sees_no_query():
    assert allowed(LAYOUT, "context", "context").all()
    for block in ("vision", "latent", "action"):
        assert not allowed(LAYOUT, "context", block).any()


def test_visual_cot_queries_read_the_context_and_each_other_only():
    assert allowed(LAYOUT, "vision", "context").all() and allowed(LAYOUT, "vision", "vision").all()
    assert not allowed(LAYOUT, "vision", "latent").any() and not allowed(LAYOUT, "vision", "action").any()


def test_latent_queries_are_causal_across_keyframes_and_full_inside_one():
    z = allowed(LAYOUT, "latent", "latent")  # (N*T, N*T)
    keyframe = torch.arange(3).repeat_interleave(2)
    assert torch.equal(z, keyframe[None, :] <= keyframe[:, None])
    assert allowed(LAYOUT, "latent", "context").all() and allowed(LAYOUT, "latent", "vision").all()
    assert not allowed(LAYOUT, "latent", "action").any()


def test_action_queries_read_everything():
    for block in ("context", "vision", "latent", "action"):
        assert allowed(LAYOUT, "action", block).all()


def test_the_causal_ablation_is_token_level_causal_over_the_same_sequence():
    mask = attention_mask(LAYOUT, "causal")
    assert torch.equal(~mask, torch.ones(LAYOUT.length, LAYOUT.length, dtype=torch.bool).tril())
    assert mask.shape == attention_mask(LAYOUT).shape


def test_without_stages_the_layout_has_no_such_blocks():
    layout = TokenLayout(context=4, vision=0, latent_frames=0, latent_tokens=4, action=3)
    assert layout.length == 7 and allowed(layout, "action", "context").all()
    assert not allowed(layout, "context", "action").any()


def tiny_model(attention: str = "synergistic") -> VlaModel:
    torch.manual_seed(0)
    config = vla_preset("tiny", {"attention": attention, "trunk": {"d_model": 32, "heads": 2, "layers": 2,
                                                                   "ff_dim": 64}})
    return VlaModel(config, NormStats.identity(7, 7)).eval()


def trunk_out(model: VlaModel, sequence: torch.Tensor) -> torch.Tensor:
    return model.trunk(sequence, mask=model.mask)


def perturbed(model: VlaModel, block: str, index: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(trunk output, trunk output with the inputs of `block` (or one of its tokens) replaced by noise)."""
    g = torch.Generator().manual_seed(1)
    cfg = model.config
    features = torch.randn(1, 2, cfg.inputs.history, 112, cfg.feature_grid, cfg.feature_grid, generator=g)
    sequence = model.sequence(features, torch.randn(1, 384, generator=g), torch.randn(1, 7, generator=g))
    other = sequence.clone()
    where = model.layout.slice(block)
    rows = range(where.start, where.stop) if index is None else [where.start + index]
    for r in rows:
        other[:, r] = torch.randn(sequence.shape[-1], generator=g)
    with torch.no_grad():
        return trunk_out(model, sequence), trunk_out(model, other)


def test_no_query_reaches_the_context():
    model = tiny_model()
    context = model.layout.slice("context")
    for block in ("vision", "latent", "action"):
        a, b = perturbed(model, block)
        assert torch.equal(a[:, context], b[:, context]), block


def test_the_predicted_frame_is_a_function_of_the_past_only():
    model = tiny_model()
    vision = model.layout.slice("vision")
    for block in ("latent", "action"):
        a, b = perturbed(model, block)
        assert torch.equal(a[:, vision], b[:, vision]), block
    a, b = perturbed(model, "context", index=0)  # the context does reach it
    assert not torch.allclose(a[:, vision], b[:, vision])


def test_a_later_keyframe_of_the_plan_does_not_reach_an_earlier_one():
    model = tiny_model()
    t = model.layout.latent_tokens
    latent = model.layout.slice("latent")
    a, b = perturbed(model, "latent", index=2 * t)  # the first token of keyframe 3
    first_two = slice(latent.start, latent.start + 2 * t)
    assert torch.equal(a[:, first_two], b[:, first_two])
    assert not torch.allclose(a[:, latent.start + 2 * t:latent.stop], b[:, latent.start + 2 * t:latent.stop])
    a, b = perturbed(model, "action")
    assert torch.equal(a[:, latent], b[:, latent])


def test_the_action_queries_read_the_predicted_frame_and_the_plan():
    model = tiny_model()
    action = model.layout.slice("action")
    for block in ("vision", "latent"):
        a, b = perturbed(model, block)
        assert not torch.allclose(a[:, action], b[:, action]), block


def test_with_causal_attention_an_earlier_query_block_is_read_by_the_context_of_none():
    model = tiny_model("causal")
    context, vision = model.layout.slice("context"), model.layout.slice("vision")
    a, b = perturbed(model, "vision")
    assert torch.equal(a[:, context], b[:, context])  # causal: nothing later reaches an earlier token either
    a, b = perturbed(model, "context", index=model.layout.context - 1)  # the last context token (the state)
    assert torch.equal(a[:, :context.stop - 1], b[:, :context.stop - 1])  # causal inside C, unlike synergistic
    assert not torch.allclose(a[:, vision], b[:, vision])
