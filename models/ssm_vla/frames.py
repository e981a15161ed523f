"""Camera frames as models take them: one resize shared by training (feature caches, targets) and inference.

Training and deployment must prepare frames identically (a policy that reads frames differently from its
dataset fails quietly), so both call these functions. RGB is resized bilinearly with antialiasing; depth with
nearest-exact, so a missing return (0) never blends into a valid one.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

RGB_RESIZE = "bilinear-antialias"  # named in feature-cache keys: a changed resize never reads an old cache


def resize_square(x: torch.Tensor, size: int, depth: bool = False) -> torch.Tensor:
    """Square frames (..., C, H, H) float RGB in [0, 1], or (..., H, H) depth, resized to size x size."""
    h, w = x.shape[-2:]
    if h != w:
        raise ValueError(f"frames are {h}x{w}, not square; resizing to {size}x{size} would distort them: "
                         "crop them square first")
    if (h, w) == (size, size):
        return x
    if depth:
        lead = x.shape[:-2]
        out = F.interpolate(x.reshape(-1, 1, h, w), size=(size, size), mode="nearest-exact")
        return out.reshape(*lead, size, size)
    lead = x.shape[:-3]
    out = F.interpolate(x.reshape(-1, *x.shape[-3:]), size=(size, size), mode="bilinear", antialias=True,
                        align_corners=False).clamp(0, 1)
    return out.reshape(*lead, x.shape[-3], size, size)


def rgb_channels_first(x: torch.Tensor) -> torch.Tensor:
    """(..., H, W, 3) uint8 RGB -> (..., 3, H, W) float in [0, 1]."""
    if x.dtype != torch.uint8 or x.shape[-1] != 3:
        raise ValueError(f"expected uint8 RGB frames (..., H, W, 3), got {x.dtype} {tuple(x.shape)}")
    return x.movedim(-1, -3).float() / 255.0


def resize_rgb_uint8(x: torch.Tensor, size: int) -> torch.Tensor:
    """(..., H, H, 3) uint8 RGB resized to (..., size, size, 3) uint8 (rounded): VisualCoT's current and target
    frames, prepared once per episode in training and the same way at inference."""
    if x.shape[-3] == size:
        return x
    out = resize_square(x.movedim(-1, -3).float() / 255.0, size)
    return (out * 255.0).round().to(torch.uint8).movedim(-3, -1)
