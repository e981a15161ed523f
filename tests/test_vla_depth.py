"""Pseudo-depth: the closed-form (a, b) alignment of a monocular estimate to sparse metric points."""

from __future__ import annotations

import pytest
import torch
from ssm_vla.vla import DepthAlignmentError, align_depth, pseudo_depth


def test_an_affine_monocular_estimate_is_aligned_exactly():
    metric = 0.4 + torch.rand(2, 16, 16)
    mono = (metric - torch.tensor([0.1, -0.3]).view(2, 1, 1)) / torch.tensor([2.0, 0.5]).view(2, 1, 1)
    sparse = torch.zeros_like(metric)
    sparse[:, ::4, ::4] = metric[:, ::4, ::4]  # 16 "SfM" points per image
    a, b = align_depth(mono, sparse)
    assert torch.allclose(a, torch.tensor([2.0, 0.5]), atol=1e-4) and torch.allclose(b, torch.tensor([0.1, -0.3]), atol=1e-4)
    assert torch.allclose(pseudo_depth(mono, sparse), metric, atol=1e-4)


def test_the_fit_is_least_squares_over_the_sparse_points_only():
    mono = torch.tensor([[1.0, 2.0, 3.0, 100.0]])
    sparse = torch.tensor([[2.0, 4.1, 5.9, 0.0]])  # the last pixel has no point: its mono value must not count
    a, b = align_depth(mono, sparse)
    x, y = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 4.1, 5.9])
    slope = ((x - x.mean()) * (y - y.mean())).sum() / ((x - x.mean()) ** 2).sum()
    assert float(a) == pytest.approx(float(slope), abs=1e-5)
    assert float(b) == pytest.approx(float(y.mean() - slope * x.mean()), abs=1e-5)


def test_too_few_points_or_a_flat_estimate_is_refused():
    with pytest.raises(DepthAlignmentError, match="at least 2 sparse points"):
        align_depth(torch.rand(8, 8), torch.zeros(8, 8))
    sparse = torch.zeros(8, 8)
    sparse[0, :4] = 1.0
    with pytest.raises(DepthAlignmentError, match="constant"):
        align_depth(torch.ones(8, 8), sparse)
