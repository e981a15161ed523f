"""Shared pieces of the SSM-VLA tests: small configs and synthetic batches in the layout VlaWindows yields."""

from __future__ import annotations

import functools
from pathlib import Path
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


SMALL_RUN = ["vla.optim.batch_size=4", "train.val_every=10", "train.checkpoint_every=10", "train.val_batches=2",
             "train.keep_checkpoints=0"]
SHRINK = [f"vla.trunk.{k}={v}" for k, v in SMALL_TRUNK.items()] + [
    f"vla.action.{k}={v}" for k, v in SMALL_HEADS.items()] + [f"vla.vision.{k}={v}" for k, v in SMALL_VISION.items()]


def synthetic_dataset(root: Path, episodes: int = 4, size: tuple[int, int] = (64, 64)) -> Path:
    """A dataset built from synthetic bags (both cameras at `size`), a quarter of it for validation."""
    from ssm_vla.data.dataset import DatasetConfig, build_dataset, find_bags
    from synthetic_bags import Recipe, write_episode

    for i in range(episodes):
        write_episode(root / "bags" / f"ep{i}", Recipe(seed=i, size=size))
    build_dataset(find_bags(root / "bags"), root / "ds", DatasetConfig(val_fraction=0.25), progress=False)
    return root / "ds"


def small_lam(data: Path, out: Path, steps: int = 4) -> Path:
    """A tiny F-LAM run on `data` (single-threaded, a few steps): its tokens are what the plan predicts."""
    from lam_helpers import frozen_parts
    from ssm_vla.lam.train import resolve_run_config, train_lam

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        config, train = resolve_run_config("tiny", ["lam.optim.batch_size=4", "train.val_every=10",
                                                    "train.checkpoint_every=10", "train.val_batches=1"], steps=steps)
        return train_lam(config, train, data, out, progress=False, frozen=frozen_parts()).run_dir
    finally:
        torch.set_num_threads(threads)


def small_vla(data: Path, out: Path, lam: Path | None = None, steps: int = 20, sets=(), preset: str = "tiny",
              ablations=(), lpips=None, **kwargs):
    """A test-size VLA run (train_vla's result); torch's thread count is put back afterwards."""
    from lam_helpers import frozen_parts
    from ssm_vla.vla.train import resolve_run_config, train_vla

    shrink = SHRINK if preset != "baseline_act" else SHRINK[:len(SMALL_TRUNK) + len(SMALL_HEADS)]
    vla, train = resolve_run_config(preset, [*SMALL_RUN, *shrink, *sets], ablations, steps=steps)
    threads = torch.get_num_threads()
    try:
        return train_vla(vla, train, data, out, lam=lam, progress=False, lpips=lpips or frozen_parts()[1],
                         encoders=vla_encoders(), **kwargs)
    finally:
        torch.set_num_threads(threads)


def vla_encoders():
    """(image encoder, language encoder) for VlaTask / Policy.load, built once."""
    from lam_helpers import frozen_parts

    return frozen_parts()[0], frozen_language()
