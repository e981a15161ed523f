"""sensor_msgs/Image bytes to numpy and back, for the encodings camera drivers publish.

Colour: rgb8, bgr8, rgba8, bgra8 and mono8 become an H x W x 3 uint8 RGB array. Depth: 16UC1
(millimetres, 0 = no return; RealSense and most depth drivers) and 32FC1 (metres; NaN, inf or 0 = no
return; the sim bridge) become an H x W float32 array in metres with every invalid pixel set to 0,
so consumers have one invalid marker. Row padding (`step` larger than width x pixel size) and
big-endian data are honoured. The arrays are views of the message buffer where no conversion is
needed: decoding costs no copy for rgb8. unchanged_rgb8 and unchanged_depth tell when a message
already holds exactly what the Observation carries, so it can be passed on without a copy.
image_problem is the one test of whether a message's encoding, size, step and data length fit
together; the decoders and the bag check (ssm_vla.data.bags.check_episode) both use it.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

# encoding -> (channels, order of R, G, B in the pixel); mono8 repeats its one channel.
_COLOR = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0)),
          "mono8": (1, (0, 0, 0))}
# encoding -> (numpy scalar type without byte order, metres per unit)
_DEPTH = {"16UC1": ("u2", 0.001), "32FC1": ("f4", 1.0)}
_UNITS = {"16UC1": "millimetres", "32FC1": "metres"}
# encoding -> bytes per pixel. mono16 is sized but decoded by neither decoder (it is neither colour
# nor metric depth): a recording that holds it on a topic the stack does not read still checks as good.
_PIXEL_BYTES = {**{e: channels for e, (channels, _) in _COLOR.items()},
                **{e: np.dtype(kind).itemsize for e, (kind, _) in _DEPTH.items()}, "mono16": 2}
COLOR_ENCODINGS: tuple[str, ...] = tuple(_COLOR)
DEPTH_ENCODINGS: tuple[str, ...] = tuple(_DEPTH)
IMAGE_ENCODINGS: tuple[str, ...] = tuple(_PIXEL_BYTES)  # every encoding image_problem can size


class ImageLike(Protocol):
    """The fields of sensor_msgs/Image this module reads."""

    encoding: str
    height: int
    width: int
    step: int
    is_bigendian: int
    data: Any  # bytes-like: bytes, array.array('B'), memoryview


def _named(encoding: str) -> str:
    return f"{encoding!r}" + (f" ({_UNITS[encoding]})" if encoding in _UNITS else "")


def image_problem(msg: ImageLike, encodings: Collection[str] = IMAGE_ENCODINGS) -> str | None:
    """Why msg is not a readable image in one of `encodings`, or None when it is.

    The one test of a sensor_msgs/Image's layout: an accepted encoding, at least one pixel, a step
    that holds a row, and exactly step x height data bytes. It reads only those fields and the
    data's length, never the pixels, so checking a whole recording costs no decoding. The message
    carries no topic: callers prefix it with theirs. `encodings` must be among IMAGE_ENCODINGS.
    """
    encoding = msg.encoding
    if encoding not in encodings:
        kind = ("colour " if set(encodings) <= set(_COLOR) else "depth " if set(encodings) <= set(_DEPTH) else "")
        expected = _named(next(iter(encodings))) if len(encodings) == 1 else \
            "one of " + ", ".join(map(_named, encodings))
        return f"{kind}encoding {encoding!r}, expected {expected}"
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        return f"{encoding} image of {h}x{w} pixels: nothing to decode"
    row = w * _PIXEL_BYTES[encoding]
    if step < row:
        return f"step {step} is shorter than one {encoding} row of {w} pixels ({row} bytes)"
    nbytes = memoryview(msg.data).nbytes
    if nbytes != step * h:
        return f"{encoding} {h}x{w} with step {step} needs {step * h} bytes, data has {nbytes}"
    return None


def _check(msg: ImageLike, encodings: Collection[str], source: str) -> None:
    problem = image_problem(msg, encodings)
    if problem:
        raise ValueError(f"{source}: {problem}")


def _strided(msg: ImageLike, dtype: np.dtype, channels: int) -> np.ndarray:
    """A zero-copy (H, W, channels) view of msg.data that skips the row padding (msg passed _check)."""
    step = int(msg.step)
    return np.ndarray((int(msg.height), int(msg.width), channels), dtype=dtype, buffer=memoryview(msg.data).cast("B"),
                      strides=(step, channels * dtype.itemsize, dtype.itemsize))


def decode_color(msg: ImageLike, source: str = "image") -> np.ndarray:
    """H x W x 3 uint8 RGB. A view of msg.data for rgb8 (read-only); a copy for the other encodings.

    `source` names the topic in errors. Raises ValueError (`source`: image_problem's message) for an
    encoding that is not a colour one or for data that does not match height, width and step.
    """
    _check(msg, COLOR_ENCODINGS, source)
    channels, order = _COLOR[msg.encoding]
    pixels = _strided(msg, np.dtype(np.uint8), channels)
    if msg.encoding == "rgb8":
        return pixels
    return np.ascontiguousarray(pixels[..., list(order)])


def decode_depth(msg: ImageLike, source: str = "depth") -> np.ndarray:
    """H x W float32 metres, a new array; pixels without a valid return are 0.

    16UC1 is read as millimetres, 32FC1 as metres (NaN, +-inf and negative values become 0).
    Raises ValueError as decode_color does, for an encoding that is not a depth one.
    """
    _check(msg, DEPTH_ENCODINGS, source)
    kind, metres_per_unit = _DEPTH[msg.encoding]
    dtype = np.dtype((">" if msg.is_bigendian else "<") + kind)
    raw = _strided(msg, dtype, 1)[..., 0]
    if kind == "u2":  # integers: 0 is the only invalid value, and it stays 0 when scaled
        return raw.astype(np.float32) * np.float32(metres_per_unit)
    depth = raw.astype(np.float32)  # a native-endian copy
    depth[~(np.isfinite(depth) & (depth > 0))] = 0.0
    return depth


_FIRST_NON_FINITE_F4 = 0x7F800000  # +inf as bits; NaNs are above it, negative values have the sign bit


def unchanged_rgb8(msg: ImageLike) -> bool:
    """True when msg.data is already what an rgb8 Observation image carries: rgb8 without row padding.

    Then encode_rgb8(decode_color(msg)) would give the same bytes, and the message can go as it is.
    """
    return msg.encoding == "rgb8" and int(msg.step) == 3 * int(msg.width)


def unchanged_depth(msg: ImageLike, source: str = "depth") -> np.ndarray | None:
    """A zero-copy H x W float32 view of msg.data when decode_depth would change nothing, else None.

    That is little-endian 32FC1 without row padding whose every pixel is a finite value >= +0.0: then
    encode_32fc1(decode_depth(msg)) gives msg.data back byte for byte. NaN, +-inf, -0.0 or any
    negative value means a conversion (they become +0.0). Raises ValueError as decode_depth does for
    data that does not match height and step.
    """
    if msg.encoding != "32FC1" or msg.is_bigendian or int(msg.step) != 4 * int(msg.width):
        return None
    _check(msg, DEPTH_ENCODINGS, source)
    depth = _strided(msg, np.dtype("<f4"), 1)[..., 0]
    # One pass over the bits: finite values >= +0.0 are exactly the bit patterns below +inf's.
    if depth.size and int(depth.view("<u4").max()) >= _FIRST_NON_FINITE_F4:
        return None
    return depth


@dataclass(frozen=True)
class EncodedImage:
    """Field values for a sensor_msgs/Image (the caller adds the header)."""

    encoding: str
    height: int
    width: int
    step: int
    data: bytes
    is_bigendian: int = 0


def encode_rgb8(rgb: np.ndarray) -> EncodedImage:
    """An H x W x 3 uint8 array as rgb8 (tightly packed rows)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb8 needs an H x W x 3 uint8 array, got shape {rgb.shape} of {rgb.dtype}")
    h, w, _ = rgb.shape
    return EncodedImage("rgb8", h, w, 3 * w, np.ascontiguousarray(rgb).tobytes())


def encode_32fc1(depth: np.ndarray) -> EncodedImage:
    """An H x W array of metres as little-endian 32FC1. A 0 x 0 array gives the empty image that
    marks a camera without depth."""
    if depth.ndim != 2:
        raise ValueError(f"32FC1 needs an H x W array, got shape {depth.shape}")
    h, w = depth.shape
    return EncodedImage("32FC1", h, w, 4 * w, np.ascontiguousarray(depth, dtype="<f4").tobytes())


NO_DEPTH = np.zeros((0, 0), dtype=np.float32)  # what a camera without a depth stream carries
