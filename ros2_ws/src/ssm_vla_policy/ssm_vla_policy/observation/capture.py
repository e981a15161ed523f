"""Local cameras through OpenCV (cv2.VideoCapture): plain USB cameras with no ROS driver.

Each camera is read in a thread of its own (read() blocks until the device delivers a frame) and
every frame is handed to a callback with its capture time. The time is taken when read() returns,
on the caller's clock; V4L2 buffers a frame or two, so it is late by up to a frame period.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import cv2
import numpy as np


def open_capture(device: str) -> cv2.VideoCapture:
    """A device index ("0") or a path/URL; raises ValueError naming the device when it does not open."""
    capture = cv2.VideoCapture(int(device) if device.isdigit() else device)
    if not capture.isOpened():
        capture.release()
        raise ValueError(f"OpenCV cannot open camera device {device!r}")
    return capture


def bgr_to_rgb(frame: np.ndarray, source: str = "opencv") -> np.ndarray:
    """A frame as cv2 returns it (H x W x 3 BGR, or H x W grey) as H x W x 3 uint8 RGB."""
    if frame.dtype != np.uint8:
        raise ValueError(f"{source}: expected 8-bit frames, got {frame.dtype}")
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    raise ValueError(f"{source}: unexpected frame shape {frame.shape}")


class CaptureThread:
    """Reads one device until stopped; on_frame(rgb, capture_time) for each frame."""

    def __init__(self, name: str, device: str, clock: Callable[[], float],
                 on_frame: Callable[[np.ndarray, float], None], on_error: Callable[[str], None] | None = None):
        self.name, self.device = name, device
        self._capture = open_capture(device)
        self._clock, self._on_frame, self._on_error = clock, on_frame, on_error
        self._stop = threading.Event()
        self.frames = 0
        self.ended: str | None = None  # why reading stopped (device gone, end of a file)
        self._thread = threading.Thread(target=self._run, name=f"capture-{name}", daemon=True)

    def start(self) -> CaptureThread:
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                ok, frame = self._capture.read()
                stamp = self._clock()
                if not ok:
                    self.ended = f"{self.name}: no frame from OpenCV device {self.device!r} (unplugged, or end of file)"
                    if self._on_error:
                        self._on_error(self.ended)
                    return
                self.frames += 1
                self._on_frame(bgr_to_rgb(frame, f"{self.name} ({self.device})"), stamp)
        finally:
            self._capture.release()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
