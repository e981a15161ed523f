"""camera_ingest's configuration: one typed dataclass, filled from the node's ROS parameters."""

from __future__ import annotations

from dataclasses import dataclass

from ssm_vla.config import bounded, check_bounds
from ssm_vla.interface import CAMERA_NAMES

SOURCES = ("topics", "opencv")


@dataclass(frozen=True)
class IngestConfig:
    cameras: tuple[str, ...] = CAMERA_NAMES
    # "topics": image topics of camera drivers (sim bridge, RealSense, ...); "opencv": local devices
    # read with cv2.VideoCapture (plain USB cameras; colour only, so Observations carry no depth).
    source: str = "topics"
    # opencv only, one per camera in `cameras` order: a device index ("0") or a path/URL
    # ("/dev/video2", "rtsp://...", a video file).
    opencv_devices: tuple[str, ...] = ("0", "1")
    output_width: int = bounded(224, 0, 4096)  # the policy's input size; 0 x 0 keeps each camera's own size
    output_height: int = bounded(224, 0, 4096)
    rate_hz: float = bounded(10.0, 0.1, 1000.0)  # at most this many Observations per second
    slop_s: float = bounded(0.02, 1e-4, 10.0)  # largest |camera stamp - reference| (and rgb-depth gap) accepted
    # largest |joint-state stamp - reference|; < 0: slop_s. A lock-step sim sets it near 0: the set waits for
    # its own tick's state, so an observation never depends on which of the two messages came first.
    state_slop_s: float = bounded(-1.0, -1.0, 10.0)
    max_age_s: float = bounded(0.5, 1e-3, 60.0)  # a stream whose newest stamp is older than this stops Observations
    frame_buffer: int = bounded(10, 1, 10_000)  # frames kept per stream while waiting for the rest of a set
    publish_viewer_images: bool = True  # observation/<camera>/... for viewers (only when subscribed)
    # A camera whose colour frames repeat byte for byte this many times in a row is frozen: its frames are dropped
    # (no Observation) until one differs. 0: off, the default, because the sim renders a still scene identically;
    # real sensors never repeat a frame exactly, so a real cell sets it (e.g. 30: 1 s at 30 fps).
    frozen_after_frames: int = bounded(0, 0, 100_000)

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
