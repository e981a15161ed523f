"""A camera that repeats one picture with fresh stamps (a hung driver, a stuck USB buffer): ROS-free.

Stamps and ages cannot see it: the frames come on time. Their content can: a run of byte-identical colour
frames means the picture stopped, unless nothing in view moved. A real sensor's noise makes two frames of even
a still scene differ; a renderer has none (the sim renders a still scene identically). So with more than one
camera, a camera counts as frozen only while another camera's picture changes (the scene is not still);
alone, it counts as frozen after the run of repeats. The check is off unless a frame count is set
(`frozen_after_frames`).
"""

from __future__ import annotations

import zlib


class RepeatedFrames:
    """Per camera: how many colour frames in a row were identical to the one before."""

    def __init__(self, frozen_after: int, cameras: tuple[str, ...] = ()):
        if frozen_after < 0:
            raise ValueError(f"frozen_after must be >= 0 (0: off), got {frozen_after}")
        self.frozen_after = frozen_after
        self.cameras = tuple(cameras)  # the camera set; () counts every camera as alone
        self._last: dict[str, int] = {}
        self.repeats: dict[str, int] = {}
        # Found frozen, until its own picture changes: once the arm holds (because no observation comes) the
        # other camera's picture stops changing too, and the freeze could no longer be told from a still scene.
        self._latched: set[str] = set()

    def frozen(self, camera: str, data: bytes | memoryview) -> bool:
        """Note one frame's bytes; whether the camera counts as frozen with it (its frame is not to be used)."""
        if not self.frozen_after:
            return False
        digest = zlib.crc32(data)
        repeats = self.repeats.get(camera, 0) + 1 if self._last.get(camera) == digest else 0
        self._last[camera], self.repeats[camera] = digest, repeats
        if repeats == 0:
            self._latched.discard(camera)
        if camera in self._latched:
            return True
        if repeats < self.frozen_after:
            return False
        # alone; or another camera saw its picture change within the last half of this one's run of repeats
        # (cameras' frames interleave: in a still scene their counts climb together, a frame apart)
        others = [c for c in self.cameras if c != camera]
        if any(c not in self.repeats for c in others):
            return False  # another camera has not shown a picture yet: a still scene cannot be told from a freeze
        if others and not any(self.repeats[c] <= self.frozen_after // 2 for c in others):
            return False
        self._latched.add(camera)
        return True
