"""Vector quantiser: nearest codes, straight-through gradients, EMA codebook, dead codes brought back."""

from __future__ import annotations

import math

import pytest
import torch
from ssm_vla.lam.config import QuantizerConfig
from ssm_vla.lam.quantizer import VectorQuantizer


def _vq(**overrides) -> VectorQuantizer:
    torch.manual_seed(0)
    return VectorQuantizer(QuantizerConfig(**{"codebook_size": 8, "code_dim": 4, **overrides}))


def test_each_vector_maps_to_its_nearest_code():
    vq = _vq().eval()
    vq.codebook.copy_(torch.eye(8, 4) * 10)  # codes 0..3 on the axes, codes 4..7 at the origin
    z = torch.tensor([[9.0, 0, 0, 1], [0, 0, 11, 0], [0, 8, 1, 0]])
    out = vq(z)
    assert out.indices.tolist() == [0, 2, 1]
    assert torch.equal(out.quantized, vq.codebook[out.indices])


def test_gradient_passes_straight_through_the_quantiser():
    vq = _vq().eval()
    z = torch.randn(5, 4, requires_grad=True)
    weights = torch.randn(5, 4)
    (vq(z).quantized * weights).sum().backward()
    assert torch.equal(z.grad, weights)


def test_commitment_loss_is_beta_times_the_squared_distance_to_the_codes():
    vq = _vq(commitment_weight=0.25).eval()
    z = torch.randn(6, 4)
    out = vq(z)
    expected = 0.25 * (z - vq.codebook[out.indices]).pow(2).mean()
    assert float(out.commitment_loss) == pytest.approx(float(expected), rel=1e-5)


def test_first_training_batch_initialises_the_codebook_from_the_data():
    vq = _vq().train()
    z = torch.randn(64, 4) * 5 + 20
    vq(z)
    assert bool(vq.initialised)
    assert float((vq.codebook - 20).abs().mean()) < 10  # codes sit among the data, not at the 0.02-scale init


def test_ema_moves_a_used_code_towards_the_mean_of_its_vectors():
    vq = _vq(ema_decay=0.5, dead_code_threshold=0.0).train()
    vq(torch.randn(64, 4))  # initialise
    target = vq.codebook[3].clone() + 0.5
    for _ in range(20):
        vq(target.expand(16, 4).clone())
    assert torch.allclose(vq.codebook[3], target, atol=1e-3)


def test_eval_mode_leaves_the_codebook_alone():
    vq = _vq().train()
    vq(torch.randn(64, 4))
    before = vq.codebook.clone()
    vq.eval()(torch.randn(64, 4) + 3)
    assert torch.equal(vq.codebook, before)


def test_dead_codes_are_restarted_from_encoder_outputs_and_used_again():
    vq = _vq(ema_decay=0.9).train()
    def data():
        return torch.randn(256, 4)

    vq(data())
    with torch.no_grad():  # push half of the codebook far from the data: nothing is assigned to it any more
        vq.codebook[:4] = 1000.0
        vq.ema_sum[:4] = 1000.0 * vq.ema_count[:4, None]
    out = vq(data())
    assert set(out.indices.tolist()).isdisjoint({0, 1, 2, 3})
    restarted = 0
    for _ in range(60):
        restarted += vq(data()).restarted
    assert restarted >= 4
    assert float(vq.codebook[:4].abs().max()) < 10  # back among the data
    assert {0, 1, 2, 3} <= set(vq(data()).indices.tolist())


def test_perplexity_and_codes_used_describe_the_batch():
    vq = _vq().eval()
    vq.codebook.copy_(torch.arange(8.0)[:, None].expand(8, 4) * 10)
    uniform = vq(vq.codebook.repeat(3, 1).clone())
    assert int(uniform.codes_used) == 8 and float(uniform.perplexity) == pytest.approx(8.0)
    single = vq(vq.codebook[2].expand(10, 4).clone())
    assert int(single.codes_used) == 1 and float(single.perplexity) == pytest.approx(1.0)
    two = vq(vq.codebook[[0, 5]].repeat(4, 1).clone())
    assert float(two.perplexity) == pytest.approx(math.exp(math.log(2)))


def test_lookup_refuses_indices_outside_the_codebook():
    with pytest.raises(ValueError, match="code indices must be in 0..7, got 0..8"):
        _vq().lookup(torch.tensor([0, 8]))


def test_a_normalising_quantiser_keeps_unit_codes_and_quantises_by_direction():
    vq = _vq(normalize=True).train()
    out = vq(torch.randn(64, 4) * 7 + 3)
    assert torch.allclose(vq.codebook.norm(dim=1), torch.ones(8), atol=1e-5)
    assert torch.allclose(out.quantized.norm(dim=-1), torch.ones(64), atol=1e-5)
    vq.eval()
    z = vq.codebook[2:3] * 50.0  # far along code 2's direction: still code 2
    assert vq(z).indices.tolist() == [2]
