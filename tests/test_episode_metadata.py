"""Episode metadata: a strict JSON round trip with a schema version."""

from __future__ import annotations

import json

import pytest
from ssm_vla.data.episode_metadata import (
    SCHEMA_VERSION,
    CameraCalibration,
    EpisodeMetadata,
    MetadataError,
)


def sample() -> EpisodeMetadata:
    return EpisodeMetadata(
        tasks=["open_drawer", "put_ball_in_box"], instructions=["open the drawer", "put the ball in the box"],
        source="scripted_expert", seed=7, variant="B", action_space="ee_delta@1", control_period_s=0.1,
        success=True, cameras={"scene": CameraCalibration(640, 480, [500.0, 0, 320, 0, 500, 240, 0, 0, 1],
                                                          [0.0] * 5, "plumb_bob", "scene_camera_optical_frame")},
        started_ns=1_700_000_000_000_000_000, ended_ns=1_700_000_012_000_000_000, extra={"operator_note": "é"})


def test_json_round_trip_gives_back_every_field():
    metadata = sample()
    again = EpisodeMetadata.from_json(metadata.to_json())
    assert again == metadata
    assert isinstance(again.cameras["scene"], CameraCalibration)


def test_json_carries_the_schema_version():
    assert json.loads(sample().to_json())["schema_version"] == SCHEMA_VERSION


def test_unknown_field_is_named():
    data = sample().to_dict() | {"sucess": True}
    with pytest.raises(MetadataError, match=r"bag_x: unknown key\(s\) sucess"):
        EpisodeMetadata.from_dict(data, where="bag_x")


def test_missing_field_is_named():
    data = sample().to_dict()
    del data["seed"]
    with pytest.raises(MetadataError, match=r"bag_x: missing field\(s\) seed"):
        EpisodeMetadata.from_dict(data, where="bag_x")


def test_other_schema_version_is_refused():
    with pytest.raises(MetadataError, match="schema_version 99 is not supported"):
        EpisodeMetadata.from_dict(sample().to_dict() | {"schema_version": 99})


def test_wrong_type_is_named():
    with pytest.raises(MetadataError, match=r"where\.seed: expected int"):
        EpisodeMetadata.from_dict(sample().to_dict() | {"seed": "seven"}, where="where")


def test_an_episode_without_tasks_is_refused():
    with pytest.raises(MetadataError, match="tasks is empty"):
        EpisodeMetadata(tasks=[], instructions=[], source="scripted_expert")


def test_calibration_needs_a_3x3_matrix():
    with pytest.raises(MetadataError, match="k has 4 values"):
        CameraCalibration(640, 480, [1.0, 0.0, 0.0, 1.0], [], "plumb_bob", "f")


def test_success_is_unknown_until_someone_says():
    assert EpisodeMetadata(tasks=["t"], instructions=[], source="me").success is None
