"""The one interface every frozen image encoder has, and the input checks they share.

Callers pass RGB images channels-first, [B, 3, H, W], either as uint8 in 0..255 or as floating point
in [0, 1]. Each encoder applies its own normalisation inside `encode`, so no caller needs to know an
encoder's mean/std or scaling. The channel order (RGB, not BGR) cannot be checked from the data:
OpenCV users must convert with cv2.cvtColor(img, cv2.COLOR_BGR2RGB) first.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch
from torch import nn

from ssm_vla.state_dicts import state_dict_problems


class EncoderError(ValueError):
    """An encoder was asked for something it cannot do: bad input, bad config, bad weights."""


class WeightsNotFoundError(EncoderError, FileNotFoundError):
    """A weights file an encoder needs is not where it was looked for."""


def weights_dir() -> Path:
    """Where `make setup` puts converted weights: <venv>/share/ssm_vla/weights (SSM_VLA_WEIGHTS_DIR overrides)."""
    override = os.environ.get("SSM_VLA_WEIGHTS_DIR")
    return Path(override) if override else Path(sys.prefix) / "share" / "ssm_vla" / "weights"


def check_images(images: torch.Tensor, who: str) -> torch.Tensor:
    """Validate an RGB batch and return it as float32 in [0, 1], [B, 3, H, W].

    Raises EncoderError naming the problem: not a tensor, wrong rank, channels-last layout, a channel
    count other than 3, an unsupported dtype, or float values outside [0, 1] (which usually means
    0..255 floats or an already-normalised image).
    """
    if not isinstance(images, torch.Tensor):
        raise EncoderError(f"{who}: expected a torch.Tensor [B, 3, H, W], got {type(images).__name__}")
    shape = tuple(images.shape)
    if images.ndim == 3 and 3 in (shape[0], shape[-1]):
        raise EncoderError(f"{who}: expected a batch [B, 3, H, W], got one image of shape {shape}; use images[None]")
    if images.ndim != 4:
        raise EncoderError(f"{who}: expected a 4-d batch [B, 3, H, W], got shape {shape}")
    if shape[1] != 3:
        if shape[-1] == 3:
            raise EncoderError(
                f"{who}: got channels-last images {shape} ([B, H, W, 3]); expected channels-first [B, 3, H, W]: "
                "use images.permute(0, 3, 1, 2)"
            )
        raise EncoderError(f"{who}: expected 3 RGB channels in dim 1, got shape {shape}")
    if images.dtype == torch.uint8:
        return images.float().div_(255.0)
    if not images.dtype.is_floating_point:
        raise EncoderError(f"{who}: expected uint8 (0..255) or float (0..1) images, got dtype {images.dtype}")
    images = images.float()
    if images.numel():
        lo, hi = float(images.min()), float(images.max())
        if lo < 0.0 or hi > 1.0:
            raise EncoderError(
                f"{who}: float images must be RGB in [0, 1], got values in [{lo:.3g}, {hi:.3g}]; "
                "pass uint8 for 0..255 images, and do not normalise them first (the encoder does)"
            )
    return images


def load_exact(model: torch.nn.Module, state: dict, what: str) -> None:
    """load_state_dict that names every missing, unexpected or mis-shaped key in one EncoderError."""
    if not isinstance(state, dict):
        raise EncoderError(f"{what}: expected a state dict (mapping of name -> tensor), got {type(state).__name__}")
    problems = state_dict_problems(model.state_dict(), state)
    if problems:
        raise EncoderError(f"{what}: " + "; ".join(problems))
    model.load_state_dict(state, strict=True)


class ImageEncoder(nn.Module):
    """A frozen image encoder: RGB batch in, spatial feature map [B, feature_dim, h, w] out.

    Subclasses set `name`, `feature_dim`, `input_size` (the size it was trained at, square) and
    `stride`, implement `check_size` and `_features` (which gets float32 [0, 1] RGB on the encoder's
    device). The module is frozen on construction: eval mode, no parameter requires grad, and
    `train()` is a no-op so a parent module's `.train()` cannot switch batch norm or dropout on.
    """

    name: str = ""
    feature_dim: int = 0
    input_size: int = 224
    stride: int = 1

    def freeze(self) -> ImageEncoder:
        for p in self.parameters():
            p.requires_grad_(False)
        return super().train(False)

    def train(self, mode: bool = True) -> ImageEncoder:  # frozen: stays in eval mode
        return self

    def check_size(self, height: int, width: int) -> None:
        """Raise EncoderError if this encoder cannot take an (height, width) input."""
        raise NotImplementedError

    def grid(self, height: int, width: int) -> tuple[int, int]:
        """The feature map's (h, w) for an (height, width) input."""
        self.check_size(height, width)
        return height // self.stride, width // self.stride

    def _features(self, images: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W] RGB (uint8 0..255 or float 0..1) -> float32 features [B, feature_dim, h, w]."""
        images = check_images(images, self.name)
        self.check_size(images.shape[-2], images.shape[-1])
        device = next(self.parameters()).device
        # no_grad rather than inference_mode: features may be saved for backward by a trained head.
        with torch.no_grad():
            return self._features(images.to(device))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.encode(images)
