"""Shared pieces of the SSM-VLA tests: small configs and synthetic batches in the layout VlaWindows yields."""

from __future__ import annotations

import functools
from typing import Any

import torch
from ssm_vla.training.run_config import merge
from ssm_vla.vla import vla_preset

SMALL_TRUNK = {"d_model": 64, "heads": 2, "layers": 2, "ff_dim": 128}
SMALL_HEADS = {"head_d_model": 64, "head_layers": 2, "head_heads": 2}
SMALL_VISION = {"decoder_d_model": 64, "decoder_layers": 1, "decoder_heads": 2, "size": 32}


def small_config(preset: str = "tiny", overrides: dict[str, Any] | None = None):
    """A preset shrunk to test size (the same structure, fewer and narrower layers)."""
    base: dict[str, Any] = {"trunk": SMALL_TRUNK, "action": SMALL_HEADS}
    if preset != "baseline_act":
        base["vision"] = SMALL_VISION
    return vla_preset(preset, merge(base, overrides or {}))


def synthetic_batch(config, batch: int = 4, size: int = 64, seed: int = 0) -> dict[str, torch.Tensor]:
    """A collated VlaWindows-style batch with random contents."""
    g = torch.Generator().manual_seed(seed)
    i, z, a = config.inputs, config.latent, config.action
    grid = config.feature_grid
    out = {
        "features": torch.randn(batch, len(i.cameras), i.history, i.image_encoder.feature_dim, grid, grid, generator=g),
        "language": torch.randn(batch, i.language_dim, generator=g),
        "proprio": torch.randn(batch, i.proprio_dim, generator=g),
        "actions": torch.randn(batch, a.horizon, 7, generator=g),
        "action_valid": torch.ones(batch, a.horizon, dtype=torch.bool),
        "current_rgb": torch.randint(0, 256, (batch, size, size, 3), generator=g, dtype=torch.uint8),
        "next_rgb": torch.randint(0, 256, (batch, size, size, 3), generator=g, dtype=torch.uint8),
        "next_depth": 0.3 + torch.rand(batch, size, size, generator=g),
        "latent_tokens": torch.randint(0, z.codebook_size, (batch, z.future, z.tokens_per_frame), generator=g),
        "latent_valid": torch.ones(batch, dtype=torch.bool),
    }
    return out


def frozen_language():
    """MiniLM, built once per test process (frozen, so tests share it)."""
    return _language()


@functools.cache
def _language():
    from ssm_vla.encoders import build_language_encoder

    return build_language_encoder("minilm_l6")


def vla_encoders():
    """(image encoder, language encoder) for VlaTask / Policy.load, built once."""
    from lam_helpers import frozen_parts

    return frozen_parts()[0], frozen_language()
