"""Center-crop to the output's aspect ratio, then resize; and the intrinsics that go with it.

The crop removes the same number of columns (or rows) on both sides so the optical axis stays near
the image centre; the resize then scales both axes by the same factor. Colour is resized with
INTER_AREA (no aliasing when shrinking), depth with INTER_NEAREST (averaging depths across an object
edge invents surfaces that are not there, and would mix invalid zeros into valid pixels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CropResize:
    """Source pixels [y0, y0 + crop_height) x [x0, x0 + crop_width) scaled to width x height."""

    source_width: int
    source_height: int
    x0: int
    y0: int
    crop_width: int
    crop_height: int
    width: int
    height: int

    @property
    def identity(self) -> bool:
        return (self.crop_width, self.crop_height, self.width, self.height) == (
            self.source_width, self.source_height, self.source_width, self.source_height)

    @property
    def scale_x(self) -> float:
        return self.width / self.crop_width

    @property
    def scale_y(self) -> float:
        return self.height / self.crop_height


def plan_crop_resize(source_width: int, source_height: int, width: int, height: int) -> CropResize:
    """The largest centred crop of the source with the output's aspect ratio, scaled to width x height."""
    if min(source_width, source_height, width, height) <= 0:
        raise ValueError(f"crop/resize needs positive sizes, got source {source_width}x{source_height} "
                         f"and output {width}x{height}")
    # Compare aspect ratios in integers: source_w / source_h > width / height means too wide.
    if source_width * height > width * source_height:
        crop_h = source_height
        crop_w = max(1, round(source_height * width / height))
    else:
        crop_w = source_width
        crop_h = max(1, round(source_width * height / width))
    return CropResize(source_width, source_height, (source_width - crop_w) // 2, (source_height - crop_h) // 2,
                      crop_w, crop_h, width, height)


def _check(image: np.ndarray, plan: CropResize, what: str) -> None:
    if image.shape[:2] != (plan.source_height, plan.source_width):
        raise ValueError(f"{what} image is {image.shape[1]}x{image.shape[0]}, the crop/resize plan is for "
                         f"{plan.source_width}x{plan.source_height}")


def _crop(image: np.ndarray, plan: CropResize) -> np.ndarray:
    return image[plan.y0:plan.y0 + plan.crop_height, plan.x0:plan.x0 + plan.crop_width]


def resize_color(rgb: np.ndarray, plan: CropResize) -> np.ndarray:
    """H x W x 3 uint8 to plan.height x plan.width x 3 (the input itself when nothing changes)."""
    _check(rgb, plan, "colour")
    if plan.identity:
        return rgb
    cropped = _crop(rgb, plan)
    if (plan.crop_width, plan.crop_height) == (plan.width, plan.height):
        return cropped
    shrinking = plan.scale_x < 1.0
    return cv2.resize(cropped, (plan.width, plan.height), interpolation=cv2.INTER_AREA if shrinking else
                      cv2.INTER_LINEAR)


def resize_depth(depth: np.ndarray, plan: CropResize) -> np.ndarray:
    """H x W float32 metres to plan.height x plan.width, nearest neighbour."""
    _check(depth, plan, "depth")
    if plan.identity:
        return depth
    cropped = _crop(depth, plan)
    if (plan.crop_width, plan.crop_height) == (plan.width, plan.height):
        return cropped
    return cv2.resize(cropped, (plan.width, plan.height), interpolation=cv2.INTER_NEAREST)


def adjust_intrinsics(k: Sequence[float], p: Sequence[float], plan: CropResize) -> tuple[list[float], list[float]]:
    """CameraInfo K (3x3) and P (3x4), row-major, for the cropped and resized image.

    Pixel centres sit at integer coordinates (the ROS/OpenCV convention), and cv2.resize maps a
    source coordinate u to (u + 0.5) * scale - 0.5; the principal point moves the same way, so a 3D
    point projects onto the same image content before and after. Focal lengths and P's Tx/Ty scale
    with the image. Distortion coefficients are in normalised coordinates and stay as they are.
    """
    k = np.asarray(k, dtype=float).reshape(3, 3).copy()
    p = np.asarray(p, dtype=float).reshape(3, 4).copy()
    if not k.any():  # an uncalibrated camera (all zeros, as camera_info_manager reports it) stays so
        return k.ravel().tolist(), p.ravel().tolist()
    sx, sy = plan.scale_x, plan.scale_y
    for m in (k, p):
        m[0, 0] *= sx
        m[0, 1] *= sx
        m[0, 2] = (m[0, 2] - plan.x0 + 0.5) * sx - 0.5
        m[1, 1] *= sy
        m[1, 2] = (m[1, 2] - plan.y0 + 0.5) * sy - 0.5
    p[0, 3] *= sx
    p[1, 3] *= sy
    return k.ravel().tolist(), p.ravel().tolist()
