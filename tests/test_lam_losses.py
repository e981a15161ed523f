"""The reconstruction loss as the paper states it, the gradient-aware depth loss, the image metrics."""

from __future__ import annotations

import math

import pytest
import torch
from lam_helpers import frozen_parts, single_thread
from ssm_vla.lam import (
    LamLossError,
    gradient_aware_log_depth_loss,
    reconstruction_loss,
)
from ssm_vla.lam.config import LossConfig
from ssm_vla.lam.losses import rgb_gradient_weight
from ssm_vla.lam.metrics import depth_absrel, psnr

pytestmark = pytest.mark.usefixtures(single_thread.__name__)


def _frames(b=2, n=3, s=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    rgb = torch.rand(b, n, 3, s, s, generator=g)
    depth = 0.3 + torch.rand(b, n, s, s, generator=g)
    return rgb, depth


def _loss(pred_rgb, pred_depth, rgb, depth, commitment=0.0, **weights):
    return reconstruction_loss(pred_rgb, pred_depth, rgb, depth, frozen_parts()[1], LossConfig(**weights),
                               torch.tensor(commitment))


def test_perfect_prediction_has_zero_loss():
    rgb, depth = _frames()
    terms = _loss(rgb, depth, rgb, depth)
    assert float(terms.total) == pytest.approx(0.0, abs=1e-6)


def test_every_term_is_positive_for_a_wrong_prediction_and_the_total_weighs_them_as_the_paper():
    rgb, depth = _frames()
    pred_rgb, pred_depth = (rgb + 0.2).clamp(0, 1), depth + 0.5
    terms = _loss(pred_rgb, pred_depth, rgb, depth, commitment=0.1, lambda_rgb=2.0, lambda_lpips=0.5,
                  lambda_depth=0.01)
    assert float(terms.rgb_l2) > 0 and float(terms.lpips) > 0 and float(terms.depth) > 0
    expected = 2.0 * (terms.rgb_l2 + 0.5 * terms.lpips) + 0.01 * terms.depth + 0.1
    assert float(terms.total) == pytest.approx(float(expected), rel=1e-5)


def test_loss_is_summed_over_the_keyframes():
    rgb, depth = _frames(n=3)
    pred = (rgb + 0.1).clamp(0, 1)
    three = _loss(pred, depth, rgb, depth)
    one = [_loss(pred[:, k:k + 1], depth[:, k:k + 1], rgb[:, k:k + 1], depth[:, k:k + 1]) for k in range(3)]
    assert float(three.total) == pytest.approx(sum(float(t.total) for t in one), rel=1e-5)


def test_l2_term_is_the_mean_squared_error():
    rgb, _ = _frames(n=1)
    terms = _loss((rgb + 0.1).clamp(0, 1), None, rgb, None)
    assert float(terms.rgb_l2) == pytest.approx(float(((rgb + 0.1).clamp(0, 1) - rgb).pow(2).mean()), rel=1e-5)
    assert terms.depth is None


def test_depth_loss_on_a_flat_image_is_the_mean_log_l1():
    flat = torch.full((1, 3, 8, 8), 0.5)
    target = torch.full((1, 8, 8), 1.0)
    loss = gradient_aware_log_depth_loss(target + 0.5, target, flat)
    assert float(loss) == pytest.approx(math.log(1.5), rel=1e-6)


def test_depth_loss_ignores_pixels_without_a_return():
    rgb = torch.full((1, 3, 8, 8), 0.5)
    target = torch.ones(1, 8, 8)
    target[:, :, :4] = 0.0  # no return on the left half
    target[:, 0, 4] = float("nan")
    pred = torch.ones(1, 8, 8)
    pred[:, :, :4] = 100.0  # wildly wrong where there is no ground truth
    pred[:, 0, 4] = 100.0
    assert float(gradient_aware_log_depth_loss(pred, target, rgb)) == 0.0


def test_depth_loss_of_an_image_without_any_return_is_zero_not_nan():
    assert float(gradient_aware_log_depth_loss(torch.ones(1, 4, 4), torch.zeros(1, 4, 4), torch.zeros(1, 3, 4, 4))) == 0


def test_depth_errors_on_image_edges_count_less_than_on_flat_regions():
    rgb = torch.zeros(1, 3, 8, 8)
    rgb[..., 4:] = 1.0  # a vertical edge between columns 3 and 4
    target = torch.ones(1, 8, 8)
    at_edge, in_flat = target.clone(), target.clone()
    at_edge[:, :, 3] += 1.0
    in_flat[:, :, 0] += 1.0
    weight = rgb_gradient_weight(rgb)
    assert float(weight[0, 0, 3]) == pytest.approx(math.exp(-1.0)) and float(weight[0, 0, 0]) == 1.0
    assert float(gradient_aware_log_depth_loss(at_edge, target, rgb)) < float(
        gradient_aware_log_depth_loss(in_flat, target, rgb))


def test_gradients_reach_the_predicted_images_through_lpips_and_depth():
    rgb, depth = _frames(n=1)
    pred_rgb = (rgb * 0.5 + 0.25).requires_grad_(True)
    pred_depth = (depth + 0.2).requires_grad_(True)
    _loss(pred_rgb, pred_depth, rgb, depth, lambda_rgb=1.0, lambda_lpips=1.0).total.backward()
    assert float(pred_rgb.grad.abs().sum()) > 0 and float(pred_depth.grad.abs().sum()) > 0


@pytest.mark.parametrize("where, term", [("rgb", "rgb_l2"), ("depth", "depth"), ("commitment", "commitment")])
def test_non_finite_loss_raises_naming_the_term(where, term):
    rgb, depth = _frames(n=1)
    pred_rgb, pred_depth, commitment = rgb.clone(), depth.clone(), 0.0
    if where == "rgb":
        pred_rgb[0, 0, 0, 0, 0] = float("nan")
    elif where == "depth":
        pred_depth[0, 0, 0, 0] = float("inf")
    else:
        commitment = float("nan")
    with pytest.raises(LamLossError, match=f"non-finite LAM loss term.*{term} ="):
        _loss(pred_rgb, pred_depth, rgb, depth, commitment=commitment)


def test_psnr_of_a_known_error_and_of_an_exact_copy():
    target = torch.zeros(2, 3, 8, 8)
    assert float(psnr(target + 0.1, target)) == pytest.approx(20.0, rel=1e-5)
    assert float(psnr(target, target)) == pytest.approx(100.0)


def test_depth_absrel_uses_valid_pixels_only():
    target = torch.tensor([[2.0, 0.0], [4.0, 1.0]])
    pred = torch.tensor([[3.0, 9.0], [4.0, 1.5]])
    assert float(depth_absrel(pred, target)) == pytest.approx((0.5 + 0.0 + 0.5) / 3)
