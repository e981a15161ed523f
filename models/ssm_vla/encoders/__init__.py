"""Frozen encoders, chosen by name: image feature maps, instruction embeddings, and LPIPS.

    build_image_encoder("efficientnet_lite0")                       # offline default, packaged ImageNet weights
    build_image_encoder("dinov2_vits14_reg", weights_path="...")    # the paper's encoder, weights from a file
    build_language_encoder("minilm_l6")                             # all-MiniLM-L6-v2, 384-d, cached
    LPIPS("alex")                                                   # perceptual loss, weights from `make setup`

Image encoders take RGB [B, 3, H, W], uint8 0..255 or float 0..1, and return [B, C, h, w]. See docs/ENCODERS.md.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # before transformers is imported: nothing reaches for a hub

from ssm_vla.config import ConfigError, from_mapping
from ssm_vla.encoders.base import (
    EncoderError,
    ImageEncoder,
    WeightsNotFoundError,
    check_images,
    weights_dir,
)

__all__ = [
    "DEFAULT_IMAGE_ENCODER",
    "IMAGE_ENCODERS",
    "LANGUAGE_ENCODERS",
    "LPIPS",
    "EncoderError",
    "ImageEncoder",
    "WeightsNotFoundError",
    "build_image_encoder",
    "build_language_encoder",
    "check_images",
    "weights_dir",
]

DEFAULT_IMAGE_ENCODER = "efficientnet_lite0"


def _efficientnet(config: dict[str, Any]) -> ImageEncoder:
    from ssm_vla.encoders.efficientnet import (
        EfficientNetLite0Config,
        EfficientNetLite0Encoder,
    )

    return EfficientNetLite0Encoder(from_mapping(EfficientNetLite0Config, config, "image encoder efficientnet_lite0"))


def _dinov2(name: str) -> Callable[[dict[str, Any]], ImageEncoder]:
    def build(config: dict[str, Any]) -> ImageEncoder:
        from ssm_vla.encoders.dinov2 import DinoV2Config, DinoV2Encoder

        return DinoV2Encoder(name, from_mapping(DinoV2Config, config, f"image encoder {name}"))

    return build


IMAGE_ENCODERS: dict[str, Callable[[dict[str, Any]], ImageEncoder]] = {
    "efficientnet_lite0": _efficientnet,
    "dinov2_vits14_reg": _dinov2("dinov2_vits14_reg"),
    "dinov2_vitb14_reg": _dinov2("dinov2_vitb14_reg"),
}
LANGUAGE_ENCODERS = ("minilm_l6",)


def build_image_encoder(name: str = DEFAULT_IMAGE_ENCODER, **config: Any) -> ImageEncoder:
    """The frozen image encoder `name`; `config` holds its options (unknown ones raise, naming the key)."""
    if name not in IMAGE_ENCODERS:
        raise EncoderError(f"unknown image encoder {name!r}; known: {', '.join(IMAGE_ENCODERS)}")
    try:
        return IMAGE_ENCODERS[name](config)
    except ConfigError as exc:
        raise EncoderError(str(exc)) from None


def build_language_encoder(name: str = "minilm_l6", **config: Any):  # -> LanguageEncoder (imported lazily)
    """The frozen language encoder `name` (only "minilm_l6": all-MiniLM-L6-v2, 384-d)."""
    if name not in LANGUAGE_ENCODERS:
        raise EncoderError(f"unknown language encoder {name!r}; known: {', '.join(LANGUAGE_ENCODERS)}")
    from ssm_vla.encoders.language import LanguageEncoder, MiniLMConfig

    try:
        return LanguageEncoder(from_mapping(MiniLMConfig, config, f"language encoder {name}"))
    except ConfigError as exc:
        raise EncoderError(str(exc)) from None


def __getattr__(name: str) -> Any:
    if name == "LPIPS":  # lazy, like the encoders: importing the package stays cheap
        from ssm_vla.encoders.lpips import LPIPS

        return LPIPS
    raise AttributeError(name)
