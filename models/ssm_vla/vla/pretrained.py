"""Bundled policies (models/pretrained/<name>/) and the export that makes one from a training run.

A bundled policy is an inference-only checkpoint: config.json (the VLA config, the training config it was
made with, the DeploymentSpec), model.safetensors and trainer.json (its step), with a MODEL_CARD.md beside
them. `checkpoint:=<name>` and `ssm-vla eval --checkpoint <name>` find it by name; anything else is a path.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ssm_vla.vla.checkpoint import VlaRunError, open_checkpoint

PRETRAINED_DIR = Path(__file__).resolve().parents[2] / "pretrained"  # models/pretrained in the repository
DEFAULT_POLICY = "ssm-vla-tiny-abc"


def bundled_policies() -> list[str]:
    if not PRETRAINED_DIR.is_dir():
        return []
    return sorted(p.name for p in PRETRAINED_DIR.iterdir() if (p / "config.json").is_file())


def resolve_policy(name_or_path: str | Path) -> Path:
    """A bundled policy's directory by name, or the given run/checkpoint path (VlaRunError if neither exists)."""
    text = str(name_or_path)
    if text and "/" not in text and (PRETRAINED_DIR / text / "config.json").is_file():
        return PRETRAINED_DIR / text
    path = Path(text).expanduser()
    if path.exists():
        return path
    bundled = ", ".join(bundled_policies()) or "none"
    raise VlaRunError(f"{text}: no such run or checkpoint directory, nor a bundled policy (bundled: {bundled})")


def export_policy(run: str | Path, out: str | Path) -> Path:
    """Copy a run's (or checkpoint's) weights and config into `out` (new), without optimiser or RNG state."""
    checkpoint = open_checkpoint(run)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise VlaRunError(f"{out}: exists and is not empty; export into a new directory")
    out.mkdir(parents=True, exist_ok=True)
    checkpoint.model_state()  # refuse an unreadable weights file before anything is written
    shutil.copyfile(checkpoint.path / "model.safetensors", out / "model.safetensors")
    (out / "config.json").write_text(json.dumps(checkpoint.config, indent=1), encoding="utf-8")
    trainer = {"step": checkpoint.step, "exported_from": str(checkpoint.path)}
    (out / "trainer.json").write_text(json.dumps(trainer, indent=1), encoding="utf-8")
    return out
