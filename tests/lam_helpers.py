"""Shared pieces of the Farsighted-LAM tests: tiny configs, frozen parts loaded once, synthetic windows."""

from __future__ import annotations

import functools
from typing import Any

import pytest
import torch
import torch.nn.functional as F
from ssm_vla.lam import LamModule, lam_preset


@pytest.fixture
def single_thread():
    """Run a test on one torch thread: on the shared 2-core machine two contended OpenMP threads make these
    small ops 10-40x slower than one (measured: a tiny LAM step 0.1 s on one thread, 2-3 s on two)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_config(overrides: dict[str, Any] | None = None):
    return lam_preset("tiny", overrides)


@functools.cache
def frozen_parts(encoder: str = "efficientnet_lite0"):
    """(image encoder, LPIPS) built once per test process: they are frozen, so tests can share them."""
    from ssm_vla.encoders import LPIPS, build_image_encoder

    return build_image_encoder(encoder), LPIPS("alex")


def tiny_module(overrides: dict[str, Any] | None = None, seed: int = 0) -> LamModule:
    torch.manual_seed(seed)
    encoder, lpips = frozen_parts()
    return LamModule(tiny_config(overrides), image_encoder=encoder, lpips=lpips)


def shifted_windows(batch: int = 4, future: int = 3, size: int = 64, step: int = 4, seed: int = 0,
                    camera: str = "scene", history: int = 2) -> dict[str, torch.Tensor]:
    """A WindowDataset-style batch whose keyframe k is the current frame shifted by k * (dy, dx) pixels,
    (dy, dx) drawn per sample in -step..step; depth follows the image (0.5..1.5 m)."""
    g = torch.Generator().manual_seed(seed)
    margin = future * step
    big = F.interpolate(torch.rand(batch, 3, 10, 10, generator=g), size=(size + 2 * margin,) * 2,
                        mode="bilinear", align_corners=False)
    shifts = torch.randint(-step, step + 1, (batch, 2), generator=g)
    frames = torch.stack([
        torch.stack([big[b, :, margin + k * int(shifts[b, 0]):margin + k * int(shifts[b, 0]) + size,
                         margin + k * int(shifts[b, 1]):margin + k * int(shifts[b, 1]) + size]
                     for k in range(future + 1)])
        for b in range(batch)])  # (B, N+1, 3, S, S)
    rgb = (frames.permute(0, 1, 3, 4, 2) * 255).round().to(torch.uint8)
    depth = 0.5 + frames.mean(2)
    return {
        f"history.rgb.{camera}": rgb[:, :1].expand(-1, history, -1, -1, -1).contiguous(),
        f"history.depth.{camera}": depth[:, :1].expand(-1, history, -1, -1).contiguous(),
        f"future.rgb.{camera}": rgb[:, 1:].contiguous(),
        f"future.depth.{camera}": depth[:, 1:].contiguous(),
        "actions": shifts.float()[:, None, :].expand(-1, 10, -1).contiguous(),
    }
