"""The SSM-VLA loss: L = L_action + lambda_latent * L_latent + lambda_vision * L_vision (the paper's weights).

- L_action (flow head): mean squared error between the predicted velocity and eps - a, over the chunk rows that
  lie inside the episode (`action_valid`; padded rows past the end carry no target, as LeRobot masks them).
  The ACT baseline's L_action is the L1 error of the regressed chunk over the same rows.
- L_latent: cross-entropy against the frozen F-LAM's tokens, summed over the N keyframes (the paper's sum over
  k), averaged over the T tokens and the windows whose keyframes lie inside the episode (`latent_valid`).
- L_vision: the LAM's reconstruction loss of the one predicted frame (L2 + lambda_lpips LPIPS on RGB, the
  gradient-aware log depth term with lambda_d), so ssm_vla.lam.losses is the one implementation of both.
Everything is computed on normalised actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ssm_vla.lam.losses import LossTerms, check_finite, reconstruction_loss
from ssm_vla.training.errors import LossError
from ssm_vla.vla.config import VlaError, VlaLossConfig


class VlaLossError(VlaError, LossError):
    """A loss term came out NaN or Inf (the message names the term)."""


def masked_mean(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean of values (B, H, ...) over the rows (B, H) where valid; 0 when no row is valid."""
    w = valid.to(values.dtype)
    per_row = values.flatten(2).mean(-1) if values.ndim > 2 else values
    return (per_row * w).sum() / w.sum().clamp_min(1.0)


def flow_loss(velocity: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    return masked_mean((velocity - target).pow(2), valid)


def regression_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    return masked_mean((pred - target).abs(), valid)


def latent_loss(logits: torch.Tensor, tokens: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of logits (B, N, T, K) against tokens (B, N, T), summed over N, for windows where valid (B,)."""
    ce = F.cross_entropy(logits.flatten(0, 2), tokens.flatten(), reduction="none").view(tokens.shape)
    per_window = ce.mean(-1).sum(-1)  # mean over T, sum over the N keyframes
    w = valid.to(per_window.dtype)
    return (per_window * w).sum() / w.sum().clamp_min(1.0)


@dataclass
class VlaLossTerms:
    total: torch.Tensor
    action: torch.Tensor
    latent: torch.Tensor | None
    vision: LossTerms | None

    def as_floats(self) -> dict[str, float]:
        out = {"loss": float(self.total.detach()), "loss_action": float(self.action.detach())}
        if self.latent is not None:
            out["loss_latent"] = float(self.latent.detach())
        if self.vision is not None:
            v = self.vision
            out.update(loss_vision=float(v.total.detach()), loss_rgb_l2=float(v.rgb_l2.detach()),
                       loss_lpips=float(v.lpips.detach()))
            if v.depth is not None:
                out["loss_depth"] = float(v.depth.detach())
        return out


def vision_loss(pred_rgb: torch.Tensor, pred_depth: torch.Tensor | None, target_rgb: torch.Tensor,
                target_depth: torch.Tensor | None, lpips: torch.nn.Module, config: VlaLossConfig) -> LossTerms:
    """L_vision of one predicted frame: rgb (B, 3, S, S), depth (B, S, S) metres or None."""
    return reconstruction_loss(pred_rgb[:, None], None if pred_depth is None else pred_depth[:, None],
                               target_rgb[:, None], None if target_depth is None else target_depth[:, None],
                               lpips, config, torch.zeros((), device=pred_rgb.device), VlaLossError, "VLA")


def total_loss(action: torch.Tensor, latent: torch.Tensor | None, vision: LossTerms | None,
               config: VlaLossConfig) -> VlaLossTerms:
    check_finite({"action": action, "latent": latent}, VlaLossError, "VLA")
    total = action
    if latent is not None:
        total = total + config.lambda_latent * latent
    if vision is not None:
        total = total + config.lambda_vision * vision.total
    check_finite({"total": total}, VlaLossError, "VLA")
    return VlaLossTerms(total, action, latent, vision)
