"""DeploymentSpec: what a trained policy expects of the robot it runs on, stored in its checkpoint.

Seer's success fell to zero from one sequence-length mismatch between training and deployment (Seer issue #7):
every shape and name a deployment must match is therefore written into the checkpoint, and `Policy.load`
(and the policy node) refuses a mismatch by field name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ssm_vla.config import ConfigError, from_mapping, to_mapping
from ssm_vla.vla.config import VlaError
from ssm_vla.vla.model import NormStats


class DeploymentMismatchError(VlaError):
    """A checkpoint that does not fit the deployment it is loaded for (names each field: checkpoint vs expected)."""


@dataclass(frozen=True)
class DeploymentSpec:
    cameras: tuple[str, ...]  # the cameras the policy reads, in its order
    camera_size: dict[str, tuple[int, int]]  # (height, width) of the frames it was trained on (camera_ingest's output)
    image_size: int  # the square size frames are resized to for the encoder
    image_encoder: str
    image_encoder_sha256: str  # the frozen encoder's weights (ssm_vla.vla.data.state_sha256)
    language_encoder: str
    history: int  # frames per camera, one control period apart
    action_space: str  # ssm_vla.action_space name, e.g. "ee_delta@1"
    action_dim: int
    horizon: int  # rows per chunk
    control_period_s: float  # seconds between chunk rows (and between history frames)
    normalization: NormStats
    vision_camera: str = ""  # the camera VisualCoT predicts ("" without stage 1)
    vision_size: int = 0
    vision_offset: int = 0  # steps ahead of the observation
    lam: dict[str, Any] | None = None  # the F-LAM whose tokens the plan predicts (run, step, codebook_id, N, K, T)
    dataset: str = ""
    action_labels: tuple[str, ...] = field(default_factory=tuple)

    def mapping(self) -> dict[str, Any]:
        return to_mapping(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str) -> DeploymentSpec:
        try:
            return from_mapping(cls, data, where=where)
        except ConfigError as exc:
            raise DeploymentMismatchError(str(exc)) from None

    def mismatches(self, expected: Mapping[str, Any]) -> list[str]:
        """'field: checkpoint X, expected Y' for every given field that differs (unknown fields raise)."""
        out = []
        for name, want in expected.items():
            if not hasattr(self, name):
                raise KeyError(f"DeploymentSpec has no field {name!r}")
            have = getattr(self, name)
            if isinstance(have, tuple):
                want = tuple(tuple(w) if isinstance(w, list) else w for w in want)
            if isinstance(have, dict):
                want = {k: tuple(v) for k, v in want.items()}
            if have != want:
                out.append(f"{name}: checkpoint {have!r}, expected {want!r}")
        return out
