"""Optimiser and learning-rate schedule of the LAM: AdamW, linear warm-up, then cosine decay (the paper's)."""

from __future__ import annotations

import math

import torch
from torch import nn

from ssm_vla.lam.config import OptimConfig


def build_optimizer(model: nn.Module, config: OptimConfig) -> torch.optim.AdamW:
    """AdamW over the parameters that require grad (frozen encoders and LPIPS have none).

    Weight decay applies to every trainable parameter: the paper gives one value (1e-5) and no exclusions.
    """
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ValueError("build_optimizer: the model has no trainable parameters")
    return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay, betas=tuple(config.betas))


def warmup_steps(total_steps: int, warmup_fraction: float) -> int:
    return max(1, round(total_steps * warmup_fraction)) if warmup_fraction > 0 else 0


def warmup_cosine(step: int, total_steps: int, warmup_fraction: float, min_lr_ratio: float = 0.0) -> float:
    """LR multiplier at optimiser step `step` (0-based): (step+1)/W for the first W = fraction*total steps,
    then a half cosine from 1 to min_lr_ratio at total_steps (held there after)."""
    warm = warmup_steps(total_steps, warmup_fraction)
    if step < warm:
        return (step + 1) / warm
    progress = min(1.0, (step - warm) / max(1, total_steps - warm))
    return min_lr_ratio + (1.0 - min_lr_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def build_scheduler(optimizer: torch.optim.Optimizer, config: OptimConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """LambdaLR following warmup_cosine; call scheduler.step() once after every optimiser step."""
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: warmup_cosine(step, config.total_steps, config.warmup_fraction, config.min_lr_ratio))
