"""How a model names the frozen image encoder it reads: enough to build it and to check a checkpoint without
loading the encoder's weights."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FrozenEncoderConfig:
    """The frozen image encoder whose feature maps a model (LAM, VLA) reads (ssm_vla.encoders.build_image_encoder).

    feature_dim and feature_stride are stated here (not looked up) so a model can be built, and a
    checkpoint checked, without loading the encoder's weights; building the encoder verifies them.
    """

    name: str = "dinov2_vitb14_reg"
    options: dict[str, Any] = field(default_factory=dict)  # e.g. {"weights_path": ".../dinov2_vitb14_reg4_pretrain.pth"}
    feature_dim: int = 768
    feature_stride: int = 14
