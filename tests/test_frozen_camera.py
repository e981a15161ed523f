"""A camera that repeats one picture with fresh stamps is caught by its identical frames."""

from __future__ import annotations

import pytest
from ssm_vla_policy.observation.frozen import RepeatedFrames


def test_a_lone_camera_counts_as_frozen_after_that_many_identical_frames_and_thaws_on_a_different_one():
    repeats = RepeatedFrames(frozen_after=3)
    assert [repeats.frozen("scene", b"a") for _ in range(5)] == [False, False, False, True, True]
    assert not repeats.frozen("scene", b"b")  # the picture changed


def test_a_camera_repeating_itself_while_another_one_sees_motion_is_frozen():
    repeats = RepeatedFrames(frozen_after=3, cameras=("scene", "wrist"))
    verdicts = []
    for i in range(5):
        repeats.frozen("wrist", f"moving {i}".encode())
        verdicts.append(repeats.frozen("scene", b"stuck"))
    assert verdicts == [False, False, False, True, True]


def test_a_frozen_camera_stays_frozen_after_the_arm_holds_until_its_own_picture_changes():
    # once no observation comes the arm holds, and the other camera's picture stops changing too
    repeats = RepeatedFrames(frozen_after=3, cameras=("scene", "wrist"))
    for i in range(5):
        repeats.frozen("wrist", f"moving {i}".encode())
        repeats.frozen("scene", b"stuck")
    still = []
    for _ in range(10):
        repeats.frozen("wrist", b"the arm holds")
        still.append(repeats.frozen("scene", b"stuck"))
    assert all(still)
    assert not repeats.frozen("scene", b"a new picture")


def test_a_still_scene_seen_identically_by_every_camera_is_not_a_frozen_camera():
    # the sim renders a still scene byte for byte the same: nothing moved, nothing is wrong
    repeats = RepeatedFrames(frozen_after=3, cameras=("scene", "wrist"))
    for _ in range(10):
        assert not repeats.frozen("wrist", b"still wrist")
        assert not repeats.frozen("scene", b"still scene")


def test_before_every_camera_has_shown_a_picture_no_camera_counts_as_frozen():
    repeats = RepeatedFrames(frozen_after=3, cameras=("scene", "wrist"))
    assert not any(repeats.frozen("wrist", b"still") for _ in range(10))


def test_off_by_default():
    repeats = RepeatedFrames(frozen_after=0)
    assert not any(repeats.frozen("scene", b"a") for _ in range(100))
    with pytest.raises(ValueError, match="frozen_after"):
        RepeatedFrames(-1)
