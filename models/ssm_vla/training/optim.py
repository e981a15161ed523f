"""Optimiser and learning-rate schedule shared by every trainer: AdamW, linear warm-up, then cosine decay.

The paper uses this recipe for both of its models (LAM: lr 1e-4, wd 1e-5; VLA: lr 1e-3, wd 1e-4; 5 % warm-up).
`optim.total_steps` and `optim.batch_size` live in OptimConfig because the schedule reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with a cosine schedule after a linear warm-up (the LAM's paper values as defaults)."""

    lr: float = 1e-4
    weight_decay: float = 1e-5
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_fraction: float = 0.05
    min_lr_ratio: float = 0.0  # the cosine ends at lr * min_lr_ratio
    # The paper says "total training step is set to 100" with no unit; the training CLI sets the real count.
    total_steps: int = 100_000
    batch_size: int = 256
    grad_clip_norm: float | None = 1.0


def optim_problems(config: OptimConfig) -> list[str]:
    """What is wrong with an OptimConfig, one line per field (empty: usable)."""
    problems = []
    if config.total_steps < 1 or config.batch_size < 1:
        problems.append(f"optim.total_steps and optim.batch_size must be >= 1, got {config.total_steps} and "
                        f"{config.batch_size}")
    if not 0.0 <= config.warmup_fraction < 1.0:
        problems.append(f"optim.warmup_fraction must be in [0, 1), got {config.warmup_fraction}")
    if config.lr <= 0 or config.weight_decay < 0 or not 0.0 <= config.min_lr_ratio <= 1.0:
        problems.append("optim.lr must be > 0, weight_decay >= 0 and min_lr_ratio in [0, 1]")
    if config.grad_clip_norm is not None and config.grad_clip_norm <= 0:
        problems.append(f"optim.grad_clip_norm must be > 0 or null (no clipping), got {config.grad_clip_norm}")
    return problems


def build_optimizer(model: nn.Module, config: OptimConfig) -> torch.optim.AdamW:
    """AdamW over the parameters that require grad (frozen encoders and LPIPS have none).

    Weight decay applies to every trainable parameter: the paper gives one value per model and no exclusions.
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
