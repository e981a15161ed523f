"""Figures of a Farsighted-LAM: reconstruction quality, codebook use, and how much the tokens say about actions.

Per batch (LamModule returns them): psnr_rgb, psnr_rgb_copy (the copy-the-current-frame baseline a useful
latent must beat), psnr_rgb_other_z (in eval mode: decoded with another window's latents, so a decoder that
ignores z shows), depth_absrel, codebook_perplexity, codes_used, tokens_per_frame. The action probe (how much
the tokens say about the recorded actions) is in ssm_vla.lam.probe.
"""

from __future__ import annotations

import math

import torch

from ssm_vla.lam.losses import depth_valid


def image_mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Each image's mean squared error, images (..., 3, H, W) -> (...)."""
    return (pred.float() - target.float()).pow(2).flatten(-3).mean(-1)


def psnr_of_mse(mse: torch.Tensor) -> torch.Tensor:
    """10 log10(1 / MSE) per image, images in [0, 1]; 100 dB for an exact copy."""
    return 10.0 * torch.log10(1.0 / mse.clamp_min(1e-10))


def psnr(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over images of 10 log10(1 / MSE), images (..., 3, H, W) in [0, 1]; 100 dB for an exact copy."""
    return psnr_of_mse(image_mse(pred, target)).mean()


def depth_absrel(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| / target over valid target pixels (NaN if there are none)."""
    valid = depth_valid(target)
    if not bool(valid.any()):
        return torch.tensor(math.nan)
    return ((pred[valid] - target[valid]).abs() / target[valid]).mean()
