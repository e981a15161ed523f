"""What one recorded episode is: task, seed, outcome, robot, cameras. Stored as JSON beside the bag.

The same JSON goes into the bag's metadata.yaml (`custom_data`, key METADATA_KEY) and into the
sidecar file `episode.json` in the bag directory, so that a reader learns what an episode is, and
whether its recording finished, without decoding the bag.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

from ssm_vla import __version__
from ssm_vla.config import ConfigError, from_mapping, to_mapping

SCHEMA_VERSION = 1
METADATA_KEY = "ssm_vla.episode"  # key in metadata.yaml custom_data


class MetadataError(ValueError):
    """Episode metadata that does not match the schema (names where it came from and the field)."""


@dataclass
class CameraCalibration:
    """Pinhole calibration of one camera at the resolution recorded (sensor_msgs/CameraInfo's fields)."""

    width: int
    height: int
    k: list[float]  # 3x3 row-major intrinsics
    d: list[float]  # distortion coefficients of distortion_model
    distortion_model: str  # e.g. "plumb_bob"
    frame_id: str  # the camera's optical frame

    def __post_init__(self) -> None:
        if len(self.k) != 9:
            raise MetadataError(f"camera calibration k has {len(self.k)} values, expected 9 (3x3)")
        if self.width <= 0 or self.height <= 0:
            raise MetadataError(f"camera calibration size {self.width}x{self.height} is not positive")


@dataclass
class EpisodeMetadata:
    """One demonstration or evaluation episode. Durations in seconds, stamps in ns since the epoch."""

    tasks: list[str]  # one task, or a chain solved in order
    instructions: list[str]  # the instruction of each task, in order (may be empty)
    source: str  # who produced the actions: "scripted_expert", "policy:<checkpoint>", or an operator's name
    seed: int | None = None
    variant: str = ""  # scene variant ("A".."D") in the sim; empty on the real robot
    robot: str = "agilex_piper"
    action_space: str = ""  # e.g. "ee_delta@1" (see ssm_vla.action_space); empty when not known
    control_period_s: float | None = None
    success: bool | None = None  # None while recording, or when nobody judged the outcome
    failure_reason: str = ""
    cameras: dict[str, CameraCalibration] = field(default_factory=dict)
    started_ns: int | None = None
    ended_ns: int | None = None
    recorder_version: str = f"ssm_vla {__version__}"
    extra: dict[str, Any] = field(default_factory=dict)  # anything else, JSON-serialisable

    def __post_init__(self) -> None:
        if not self.tasks:
            raise MetadataError("tasks is empty: an episode has at least one task")
        if not self.source:
            raise MetadataError("source is empty: say who produced the actions")

    def to_dict(self) -> dict[str, Any]:
        return {"schema_version": SCHEMA_VERSION, **to_mapping(self)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True, allow_nan=False)

    @classmethod
    def from_dict(cls, data: Any, where: str = "episode metadata") -> EpisodeMetadata:
        """Strict inverse of to_dict: unknown, missing or mistyped fields raise MetadataError naming `where`."""
        if not isinstance(data, dict):
            raise MetadataError(f"{where}: expected a JSON object, got {type(data).__name__}")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            raise MetadataError(f"{where}: schema_version {version!r} is not supported (this reader knows "
                                f"{SCHEMA_VERSION})")
        body = {k: v for k, v in data.items() if k != "schema_version"}
        # Written files always carry every field: a missing one means another writer or a damaged file.
        missing = sorted({f.name for f in dataclasses.fields(cls)} - set(body))
        if missing:
            raise MetadataError(f"{where}: missing field(s) {', '.join(missing)}")
        try:
            return from_mapping(cls, body, where=where)
        except ConfigError as exc:
            raise MetadataError(str(exc)) from None
        except MetadataError as exc:
            raise MetadataError(f"{where}: {exc}") from None

    @classmethod
    def from_json(cls, text: str, where: str = "episode metadata") -> EpisodeMetadata:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise MetadataError(f"{where}: not valid JSON: {exc}") from None
        return cls.from_dict(data, where)
