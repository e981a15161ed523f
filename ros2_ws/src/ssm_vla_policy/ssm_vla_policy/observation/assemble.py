"""One camera's matched frames turned into what an Observation carries (ROS-free).

Colour and depth are decoded (images.py), checked to be registered (same size), center-cropped and
resized to the output size with the intrinsics to match (resize.py). Frames from OpenCV arrive as
RGB arrays already and have no depth. When nothing is resized and a message already holds what the
Observation carries (rgb8, or 32FC1 metres with every pixel valid, no row padding), the message
itself is handed back to go into the Observation: no decode, no re-encode, the same bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ssm_vla.images import NO_DEPTH, decode_color, decode_depth, unchanged_depth, unchanged_rgb8
from ssm_vla_policy.observation.resize import (
    CropResize,
    adjust_intrinsics,
    plan_crop_resize,
    resize_color,
    resize_depth,
)

ZERO_K = (0.0,) * 9
ZERO_P = (0.0,) * 12


@dataclass(frozen=True)
class ProcessedCamera:
    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32 metres (0 = invalid), or 0 x 0 for a camera without depth
    k: list[float]
    p: list[float]
    width: int
    height: int
    # The input messages when they can go into the Observation as they are (see the module doc), else None
    rgb_message: Any = None
    depth_message: Any = None


class CameraProcessor:
    """Decodes and resizes one camera's frames; remembers the crop/resize plan per source size."""

    def __init__(self, name: str, output_size: tuple[int, int] | None, rgb_topic: str = "", depth_topic: str = ""):
        self.name = name
        self.output_size = output_size  # (width, height); None keeps the source size
        self._rgb_topic = rgb_topic or f"{name} rgb"
        self._depth_topic = depth_topic or f"{name} depth"
        self._plan: CropResize | None = None

    def plan(self, width: int, height: int) -> CropResize:
        if self._plan is None or (self._plan.source_width, self._plan.source_height) != (width, height):
            out_w, out_h = self.output_size or (width, height)
            self._plan = plan_crop_resize(width, height, out_w, out_h)
        return self._plan

    def process(self, rgb, depth=None, k: Sequence[float] = ZERO_K, p: Sequence[float] = ZERO_P) -> ProcessedCamera:
        """rgb: a sensor_msgs/Image-like message or an H x W x 3 RGB array; depth: an Image-like or None."""
        is_array = isinstance(rgb, np.ndarray)
        color = rgb if is_array else decode_color(rgb, self._rgb_topic)  # a view for rgb8: no copy
        h, w = color.shape[:2]
        plan = self.plan(w, h)
        rgb_message = rgb if plan.identity and not is_array and unchanged_rgb8(rgb) else None
        depth_message = None
        if depth is not None:
            metres = unchanged_depth(depth, self._depth_topic) if plan.identity else None
            if metres is not None:
                depth_message = depth
            else:
                metres = decode_depth(depth, self._depth_topic)
            if metres.shape != (h, w):
                raise ValueError(f"{self._depth_topic}: depth is {metres.shape[1]}x{metres.shape[0]} but colour is "
                                 f"{w}x{h}; depth must be registered to colour (RealSense: align_depth.enable:=true)")
            out_depth = resize_depth(metres, plan)
        else:
            out_depth = NO_DEPTH
        k_out, p_out = adjust_intrinsics(k, p, plan)
        return ProcessedCamera(resize_color(color, plan), out_depth, k_out, p_out, plan.width, plan.height,
                               rgb_message, depth_message)


def pose_of(transform: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A 4x4 homogeneous transform as (position xyz, unit quaternion xyzw), the geometry_msgs order."""
    q = pin.Quaternion(np.asarray(transform[:3, :3], dtype=float))
    q.normalize()
    position = tuple(float(v) for v in transform[:3, 3])
    return position, (float(q.x), float(q.y), float(q.z), float(q.w))
