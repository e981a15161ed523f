"""camera_ingest's configuration: one typed dataclass, filled from the node's ROS parameters."""

from __future__ import annotations

from dataclasses import dataclass

from ssm_vla.config import bounded, check_bounds, param
from ssm_vla.interface import CAMERA_NAMES

SOURCES = ("topics", "opencv")


@dataclass(frozen=True)
class IngestConfig:
    cameras: tuple[str, ...] = param(CAMERA_NAMES, "Camera names of the camera set to ingest.")
    # "topics": image topics of camera drivers (sim bridge, RealSense, ...); "opencv": local devices
    # read with cv2.VideoCapture (plain USB cameras; colour only, so Observations carry no depth).
    source: str = param("topics", "'topics': camera driver image topics; 'opencv': local devices through "
                        "cv2.VideoCapture (colour only, no depth).", choices=SOURCES)
    # opencv only, one per camera in `cameras` order: a device index ("0") or a path/URL
    # ("/dev/video2", "rtsp://...", a video file).
    opencv_devices: tuple[str, ...] = param(("0", "1"), "source=opencv: one device per camera, an index ('0') or "
                                            "a path/URL.")
    # the policy's input size; 0 x 0 keeps each camera's own size
    output_width: int = bounded(224, 0, 4096, "Observation image width (px); center-crop then resize. 0: keep.")
    output_height: int = bounded(224, 0, 4096, "Observation image height (px). 0 (with width 0): keep the camera's "
                                 "size.")
    rate_hz: float = bounded(10.0, 0.1, 1000.0, "At most this many Observations per second.")
    slop_s: float = bounded(0.02, 1e-4, 10.0, "Largest |camera stamp - reference| (and rgb-depth gap) accepted, s.")
    # largest |joint-state stamp - reference|; < 0: slop_s. A lock-step sim sets it near 0: the set waits for
    # its own tick's state, so an observation never depends on which of the two messages came first.
    state_slop_s: float = bounded(-1.0, -1.0, 10.0, "Largest |joint-state stamp - reference| (s); < 0: slop_s. "
                                  "Lock-step sim: near 0 (wait for the frames' own tick).")
    max_age_s: float = bounded(0.5, 1e-3, 60.0, "A stream whose newest stamp is older than this (s) stops the "
                               "Observations.")
    frame_buffer: int = bounded(10, 1, 10_000, "Frames kept per stream while a set waits for its other parts.")
    publish_viewer_images: bool = param(True, "Republish the Observation's images on observation/<camera>/... "
                                        "(only while someone subscribes).")
    # A camera whose colour frames repeat byte for byte this many times in a row is frozen: its frames are dropped
    # (no Observation) until one differs. 0: off, the default, because the sim renders a still scene identically;
    # real sensors never repeat a frame exactly, so a real cell sets it (e.g. 30: 1 s at 30 fps).
    frozen_after_frames: int = bounded(0, 0, 100_000, "A camera whose colour frames repeat byte for byte this many "
                                       "times in a row is frozen: its frames are dropped until one differs. 0: off "
                                       "(the sim renders a still scene identically; set it for real cameras).")

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ValueError("cameras: the camera set is empty")
        unknown = [c for c in self.cameras if c not in CAMERA_NAMES]
        if unknown:
            raise ValueError(f"cameras: unknown camera(s) {unknown}; the camera set is {', '.join(CAMERA_NAMES)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras: names repeat: {list(self.cameras)}")
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {', '.join(SOURCES)}, got {self.source!r}")
        if self.source == "opencv" and len(self.opencv_devices) != len(self.cameras):
            raise ValueError(f"opencv_devices needs one device per camera ({len(self.cameras)}: "
                             f"{', '.join(self.cameras)}), got {list(self.opencv_devices)}")
        check_bounds(self, "camera_ingest")
        if (self.output_width == 0) != (self.output_height == 0):
            raise ValueError(f"output_width and output_height must both be positive, or both 0 (keep the camera's "
                             f"size), got {self.output_width}x{self.output_height}")
        if self.slop_s >= self.max_age_s:
            raise ValueError(f"slop_s ({self.slop_s}) must be smaller than max_age_s ({self.max_age_s})")

    @property
    def has_depth(self) -> bool:
        return self.source == "topics"

    @property
    def output_size(self) -> tuple[int, int] | None:
        """(width, height), or None to keep each camera's own size."""
        return (self.output_width, self.output_height) if self.output_width else None
