"""Figures of a Farsighted-LAM: reconstruction quality, codebook use, and how much the tokens say about actions.

Per batch (LamModule returns them): psnr_rgb, psnr_rgb_copy (the copy-the-current-frame baseline a useful
latent must beat), depth_absrel, codebook_perplexity, codes_used, tokens_per_frame. Over a validation set:
action_probe_r2, a ridge-regularised linear probe from the one-hot latent tokens to the recorded actions.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ssm_vla.lam.losses import depth_valid


def psnr(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over images of 10 log10(1 / MSE), images (..., 3, H, W) in [0, 1]; 100 dB for an exact copy."""
    mse = (pred.float() - target.float()).pow(2).flatten(-3).mean(-1)
    return (10.0 * torch.log10(1.0 / mse.clamp_min(1e-10))).mean()


def depth_absrel(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| / target over valid target pixels (NaN if there are none)."""
    valid = depth_valid(target)
    if not bool(valid.any()):
        return torch.tensor(math.nan)
    return ((pred[valid] - target[valid]).abs() / target[valid]).mean()


def token_features(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """One-hot latent tokens (B, N, T) -> (B, N*T*codebook_size) float, the input of the action probe."""
    return F.one_hot(indices.long(), codebook_size).flatten(1).float()


def linear_probe_r2(x_train: torch.Tensor, y_train: torch.Tensor, x_val: torch.Tensor, y_val: torch.Tensor,
                    ridge: float = 1e-3) -> float:
    """R^2 on (x_val, y_val) of a ridge regression y ~ x W + b fitted on (x_train, y_train).

    x: (M, F) features, y: (M, A) targets (e.g. flattened action chunks). R^2 is averaged over the A
    outputs (sklearn's "uniform_average"); outputs constant on the validation set are skipped.
    """
    x_train, y_train = x_train.double(), y_train.double().flatten(1)
    x_val, y_val = x_val.double(), y_val.double().flatten(1)
    if x_train.shape[0] != y_train.shape[0] or x_val.shape[0] != y_val.shape[0]:
        raise ValueError("linear_probe_r2: features and targets must have the same number of rows")
    x_mean, y_mean = x_train.mean(0), y_train.mean(0)
    xc, yc = x_train - x_mean, y_train - y_mean  # centring fits the bias without regularising it
    gram = xc.t() @ xc + ridge * x_train.shape[0] * torch.eye(xc.shape[1], dtype=xc.dtype)
    weights = torch.linalg.solve(gram, xc.t() @ yc)
    pred = (x_val - x_mean) @ weights + y_mean
    ss_res = (y_val - pred).pow(2).sum(0)
    ss_tot = (y_val - y_val.mean(0)).pow(2).sum(0)
    keep = ss_tot > 1e-12
    if not bool(keep.any()):
        return math.nan
    return float((1.0 - ss_res[keep] / ss_tot[keep]).mean())
