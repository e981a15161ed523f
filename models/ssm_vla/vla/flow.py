"""Flow matching for action chunks: the interpolation, the training target, time sampling and the Euler sampler.

Convention (openpi's pi0; the paper's tau is 1 - t): t = 1 is pure noise, t = 0 the action chunk.

    x_t = t * eps + (1 - t) * a          eps ~ N(0, I)
    u   = eps - a                        the velocity dx_t/dt the head regresses (the paper's target eps - a)
    sampling: x_1 = eps, then x <- x - (1/S) * v(x, t) at t = 1, 1 - 1/S, .., 1/S   (S Euler steps)

For an exact straight-path velocity the sampler lands on a exactly (tests/test_vla_flow.py). Time is drawn as
Beta(1.5, 1) * 0.999 + 0.001, which favours noisy times (openpi, LeRobot); the sin-cos time embedding uses
periods 4e-3 .. 4 (openpi's posemb_sincos).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

Velocity = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t (B, H, D), t (B,)) -> v (B, H, D)


def sample_time(batch: int, beta: tuple[float, float], device: torch.device | None = None) -> torch.Tensor:
    """(batch,) flow times in [0.001, 1], Beta(beta) distributed (global RNG: reproducible under a seed)."""
    dist = torch.distributions.Beta(torch.tensor(float(beta[0]), device=device),
                                    torch.tensor(float(beta[1]), device=device))
    return dist.sample((batch,)) * 0.999 + 0.001


def interpolate(actions: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(x_t, target velocity u) for chunks (B, H, D), noise like them and times (B,)."""
    tt = t.view(-1, *([1] * (actions.ndim - 1)))
    return tt * noise + (1.0 - tt) * actions, noise - actions


def euler_sample(velocity: Velocity, noise: torch.Tensor, steps: int) -> torch.Tensor:
    """Integrate from t = 1 (noise) to t = 0 with `steps` Euler steps; returns the chunk."""
    if steps < 1:
        raise ValueError(f"the sampler needs at least one step, got {steps}")
    x = noise
    dt = 1.0 / steps
    for i in range(steps):
        t = torch.full((noise.shape[0],), 1.0 - i * dt, device=noise.device, dtype=noise.dtype)
        x = x - dt * velocity(x, t)
    return x


def time_embedding(t: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0) -> torch.Tensor:
    """Sin-cos embedding (B, dim) of times (B,) in [0, 1]."""
    if dim % 2:
        raise ValueError(f"time embedding dimension must be even, got {dim}")
    fraction = torch.linspace(0.0, 1.0, dim // 2, device=t.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** fraction
    angle = t.float()[:, None] * (2 * math.pi / period)[None, :]
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)
