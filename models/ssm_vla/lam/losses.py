"""The Farsighted-LAM reconstruction loss, as the paper states it.

    L_rgb(s, s^)   = ||s^rgb - s^rgb||_2^2 + lambda_lpips * LPIPS(s^rgb, s^rgb)
    L_depth(s, s^) = 1/|P| sum_p exp(-||grad s^rgb(p)||) * log(1 + |s^depth(p) - s^depth(p)|)
    L_rec          = sum_{k=1..N} ( lambda_rgb * L_rgb(s_{t+k}, s^_{t+k}) + lambda_d * L_depth(s_{t+k}, s^_{t+k}) )

Reading of the formulas (docs/LAM.md):
- ||.||_2^2 is the mean squared error per pixel and channel (a sum over 196x196x3 values would make
  lambda_lpips = 1 meaningless). LPIPS is ssm_vla.encoders' AlexNet LPIPS, frozen, gradients reach the images.
- lambda_rgb weighs L_rgb as a whole (the paper lists it beside lambda_lpips and lambda_d, its formula has none).
- The depth loss is DN-Splatter's gradient-aware log-L1 (the paper's reference [turkulainen2025dn]): the weight
  exp(-||grad I||) is per pixel, from the TARGET image, with grad I the channel-mean absolute forward differences
  (gx, gy) and ||grad I|| = sqrt(gx^2 + gy^2), one weight per pixel. DN-Splatter sums two terms (x- and y-weighted);
  the paper's formula has one weight per pixel, which we follow. P = pixels with a depth return (depth > 0).
- Each term is a batch mean; the N keyframes are summed, as in L_rec. The quantiser's commitment loss is added.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ssm_vla.lam.config import LamError, LossConfig
from ssm_vla.training.errors import LossError


class LamLossError(LamError, LossError):
    """A loss term came out NaN or Inf (the message names the term)."""


def rgb_gradient_weight(rgb: torch.Tensor) -> torch.Tensor:
    """exp(-||grad rgb||) per pixel: (B, 3, H, W) in [0, 1] -> (B, H, W); 1 on flat regions, smaller at edges."""
    gx = (rgb[..., :, 1:] - rgb[..., :, :-1]).abs().mean(-3)  # (B, H, W-1)
    gy = (rgb[..., 1:, :] - rgb[..., :-1, :]).abs().mean(-3)  # (B, H-1, W)
    # Forward differences; the last column / row has none and counts as flat (gradient 0).
    gx = torch.nn.functional.pad(gx, (0, 1))
    gy = torch.nn.functional.pad(gy, (0, 0, 0, 1))
    return torch.exp(-torch.sqrt(gx * gx + gy * gy))


def depth_valid(depth: torch.Tensor) -> torch.Tensor:
    """Pixels with a depth return: positive and finite (0 = no return in the dataset)."""
    return torch.isfinite(depth) & (depth > 0)


def gradient_aware_log_depth_loss(pred: torch.Tensor, target: torch.Tensor, target_rgb: torch.Tensor) -> torch.Tensor:
    """Per-image loss (B,): mean over valid pixels of exp(-||grad target_rgb||) * log(1 + |pred - target|).

    pred, target: (B, H, W) metres; target_rgb: (B, 3, H, W) in [0, 1]. An image without any valid pixel gives 0.
    """
    valid = depth_valid(target)
    weight = rgb_gradient_weight(target_rgb)
    # where(): invalid targets (0, NaN, Inf) never enter the arithmetic, so they cannot poison the gradient.
    error = torch.log1p((pred - torch.where(valid, target, pred)).abs())
    per_pixel = torch.where(valid, weight * error, torch.zeros_like(error))
    count = valid.flatten(1).sum(1)
    return per_pixel.flatten(1).sum(1) / count.clamp_min(1)


@dataclass
class LossTerms:
    total: torch.Tensor  # scalar: what backward() is called on
    rgb_l2: torch.Tensor  # scalar, summed over the N keyframes
    lpips: torch.Tensor
    depth: torch.Tensor | None
    commitment: torch.Tensor
    per_keyframe_rgb: torch.Tensor  # (N,) lambda-weighted L_rgb of each keyframe (figures per k)

    def as_floats(self) -> dict[str, float]:
        out = {"loss": float(self.total.detach()), "loss_rgb_l2": float(self.rgb_l2.detach()),
               "loss_lpips": float(self.lpips.detach()), "loss_commitment": float(self.commitment.detach())}
        if self.depth is not None:
            out["loss_depth"] = float(self.depth.detach())
        return out


def check_finite(terms: dict[str, torch.Tensor | None], error: type[LossError] = LamLossError,
                 what: str = "LAM") -> None:
    """Raise `error` naming every term that is NaN or Inf."""
    bad = [f"{name} = {float(value.detach()) if value.numel() == 1 else 'non-finite values'}"
           for name, value in terms.items() if value is not None and not bool(torch.isfinite(value.detach()).all())]
    if bad:
        raise error(f"non-finite {what} loss term(s): {', '.join(bad)}; check the inputs (NaN pixels or depth?), "
                    "the learning rate, and the model for exploding activations")


def reconstruction_loss(pred_rgb: torch.Tensor, pred_depth: torch.Tensor | None, target_rgb: torch.Tensor,
                        target_depth: torch.Tensor | None, lpips: torch.nn.Module, config: LossConfig,
                        commitment: torch.Tensor, error: type[LossError] = LamLossError,
                        what: str = "LAM") -> LossTerms:
    """L_rec over N keyframes plus the commitment loss (the VLA's vision loss is this with N = 1, no commitment).

    pred_rgb, target_rgb: (B, N, 3, S, S) in [0, 1]; pred_depth, target_depth: (B, N, S, S) metres or None
    (no depth supervision). `config` has lambda_rgb, lambda_lpips, lambda_depth. Raises `error` (LamLossError)
    naming the term if any is NaN/Inf.
    """
    if pred_rgb.shape != target_rgb.shape:
        raise LamError(f"reconstruction_loss: predicted RGB {tuple(pred_rgb.shape)} and target "
                       f"{tuple(target_rgb.shape)} differ")
    b, n = pred_rgb.shape[:2]
    flat_pred, flat_target = pred_rgb.flatten(0, 1), target_rgb.flatten(0, 1)
    l2 = (flat_pred - flat_target).pow(2).flatten(1).mean(1).view(b, n).mean(0)  # (N,)
    perceptual = lpips(flat_pred, flat_target).view(b, n).mean(0)  # (N,)
    depth = None
    if pred_depth is not None:
        if target_depth is None or target_depth.shape != pred_depth.shape:
            raise LamError(f"reconstruction_loss: predicted depth {tuple(pred_depth.shape)} needs a target of the "
                           f"same shape, got {None if target_depth is None else tuple(target_depth.shape)}")
        depth = gradient_aware_log_depth_loss(pred_depth.flatten(0, 1), target_depth.flatten(0, 1),
                                              flat_target).view(b, n).mean(0)  # (N,)
    check_finite({"rgb_l2": l2, "lpips": perceptual, "depth": depth, "commitment": commitment}, error, what)
    per_k = config.lambda_rgb * (l2 + config.lambda_lpips * perceptual)
    total = per_k.sum() + commitment
    if depth is not None:
        total = total + config.lambda_depth * depth.sum()
    check_finite({"total": total}, error, what)
    return LossTerms(total=total, rgb_l2=l2.sum(), lpips=perceptual.sum(),
                     depth=None if depth is None else depth.sum(), commitment=commitment, per_keyframe_rgb=per_k)

