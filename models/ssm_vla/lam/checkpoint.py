"""LAM checkpoints: the shared run-directory layout (ssm_vla.training.checkpoint) under the config key "lam"."""

from __future__ import annotations

from pathlib import Path

from ssm_vla.lam.config import LamError
from ssm_vla.training.checkpoint import Checkpoint
from ssm_vla.training.checkpoint import open_checkpoint as _open_checkpoint
from ssm_vla.training.errors import RunError


class LamRunError(LamError, RunError):
    """A LAM run directory or checkpoint that cannot be used as asked (names the path and the cause)."""


def open_checkpoint(path: str | Path, resumable: bool = False) -> Checkpoint:
    """A LAM checkpoint (a run directory's `last`, or a checkpoint directory); LamRunError naming what is wrong."""
    return _open_checkpoint(path, "lam", "LAM", LamRunError, resumable)
