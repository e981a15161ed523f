"""SSM-VLA checkpoints: the shared run-directory layout (ssm_vla.training.checkpoint) under the config key "vla".

config.json holds three sections: "vla" (the VlaConfig), "train" (the loop's TrainConfig) and "deployment"
(DeploymentSpec, spec.py: every shape and name a deployment must match, and the normalisation statistics).
"""

from __future__ import annotations

from pathlib import Path

from ssm_vla.training.checkpoint import Checkpoint
from ssm_vla.training.checkpoint import open_checkpoint as _open_checkpoint
from ssm_vla.training.errors import RunError
from ssm_vla.vla.config import VlaError


class VlaRunError(VlaError, RunError):
    """A VLA run directory or checkpoint that cannot be used as asked (names the path and the cause)."""


def open_checkpoint(path: str | Path, resumable: bool = False) -> Checkpoint:
    """A VLA checkpoint (a run directory's `last`, or a checkpoint directory); VlaRunError naming what is wrong."""
    checkpoint = _open_checkpoint(path, "vla", "VLA", VlaRunError, resumable)
    if "deployment" not in checkpoint.config:
        raise VlaRunError(f"{checkpoint.path / 'config.json'}: no 'deployment' section (cameras, action space, "
                          "normalisation): not a complete VLA checkpoint")
    return checkpoint
