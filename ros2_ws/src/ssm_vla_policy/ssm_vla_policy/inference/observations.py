"""Observation messages (ssm_vla_msgs/Observation) as the policy's frames, refused when they cannot be trusted.

camera_ingest already checks encodings and sizes; the policy node checks again because it may run against a
bag, another ingest node or a bad driver, and a chunk computed from a wrong image moves the arm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from ssm_vla.interface import DRIVER_JOINT_NAMES, JointStateError, joint_positions


class ObservationError(ValueError):
    """An Observation that gives no chunk (names the camera or field and the problem)."""


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds (exact, unlike float seconds)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def rgb_array(image, camera: str) -> np.ndarray:
    """A sensor_msgs/Image in rgb8 as (h, w, 3) uint8 (a copy: the message's buffer may be reused)."""
    if image.encoding != "rgb8":
        raise ObservationError(f"camera {camera!r}: rgb encoding is {image.encoding!r}, expected 'rgb8'")
    h, w, step = int(image.height), int(image.width), int(image.step)
    if h < 1 or w < 1 or step < 3 * w or len(image.data) < h * step:
        raise ObservationError(f"camera {camera!r}: rgb image of {w}x{h} with step {step} carries "
                               f"{len(image.data)} bytes")
    rows = np.frombuffer(bytes(image.data), np.uint8, count=h * step).reshape(h, step)
    return rows[:, :3 * w].reshape(h, w, 3).copy()


def frame_from_observation(msg, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]]):
    """The policy's Frame of an Observation: each of `cameras` at its (height, width), and the joint state."""
    from ssm_vla.vla.policy import Frame  # torch: only where the policy runs

    by_name = {frame.name: frame for frame in msg.cameras}
    images = {}
    for camera in cameras:
        if camera not in by_name:
            raise ObservationError(f"no image of camera {camera!r} (the observation has "
                                   f"{sorted(by_name) or 'none'}; the policy reads {list(cameras)})")
        rgb = rgb_array(by_name[camera].rgb, camera)
        if tuple(rgb.shape[:2]) != tuple(sizes[camera]):
            h, w = sizes[camera]
            raise ObservationError(f"camera {camera!r}: image is {rgb.shape[0]}x{rgb.shape[1]}, the policy was "
                                   f"trained on {h}x{w}")
        images[camera] = rgb
    try:
        proprio = joint_positions(msg.joint_state, DRIVER_JOINT_NAMES)
    except JointStateError as exc:
        raise ObservationError(str(exc)) from None
    return Frame(stamp_ns(msg.header.stamp), images, proprio)
