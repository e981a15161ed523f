"""Approximate-time matching of the camera set with the joint state, with plain numbers as stamps."""

import pytest

from ssm_vla_policy.observation.sync import ApproximateTimeSync

CAMERAS = ("scene", "wrist")


def make(**kwargs) -> ApproximateTimeSync:
    options = {"slop_s": 0.02, "max_age_s": 0.5, "rate_hz": None}
    options.update(kwargs)
    return ApproximateTimeSync(CAMERAS, **options)


def states(sync, start: float, end: float, period: float = 0.005) -> None:
    for i in range(round((end - start) / period) + 1):
        t = round(start + i * period, 6)
        sync.add_state(t, f"state@{t:.3f}")


def frame(sync, camera: str, t: float, depth_t: float | None = None) -> None:
    sync.add_rgb(camera, t, f"{camera}-rgb@{t:.3f}")
    sync.add_depth(camera, t if depth_t is None else depth_t, f"{camera}-depth@{t:.3f}")


def test_a_complete_set_matches_the_joint_state_with_the_same_stamp():
    sync = make()
    states(sync, 0.0, 1.0)
    frame(sync, "scene", 1.0)
    assert sync.match(now=1.0) is None  # the wrist is still missing
    frame(sync, "wrist", 1.0)
    matched = sync.match(now=1.0)
    assert matched.reference == 1.0 and matched.state == "state@1.000" and matched.skew_s == 0.0
    assert matched.cameras["wrist"].rgb == "wrist-rgb@1.000" and matched.cameras["wrist"].depth == "wrist-depth@1.000"


def test_reference_is_the_middle_of_the_camera_stamps_with_the_joint_state_nearest_it():
    sync = make()
    states(sync, 0.0, 1.1)
    frame(sync, "scene", 1.000)
    frame(sync, "wrist", 1.012)
    matched = sync.match(now=1.1)
    assert matched.reference == pytest.approx(1.006)
    assert matched.state_stamp == pytest.approx(1.005) and matched.state == "state@1.005"
    assert matched.skew_s == pytest.approx(0.006)


def test_skew_counts_the_joint_state_too():
    sync = make()
    states(sync, 0.0, 1.0, period=0.05)  # a slow state stream: the nearest state is 10 ms off
    frame(sync, "scene", 0.96)
    frame(sync, "wrist", 0.96)
    matched = sync.match(now=1.0)
    assert matched.reference == 0.96 and matched.state_stamp == pytest.approx(0.95)
    assert matched.skew_s == pytest.approx(0.01)


def test_rgb_and_depth_of_one_camera_pair_within_slop():
    sync = make()
    states(sync, 0.0, 1.1)
    frame(sync, "scene", 1.0, depth_t=1.015)
    frame(sync, "wrist", 1.0)
    matched = sync.match(now=1.1)
    assert matched.cameras["scene"].stamp == 1.0 and matched.cameras["scene"].depth_stamp == 1.015


def test_rgb_whose_depth_is_beyond_slop_is_dropped_with_a_reason():
    sync = make()
    states(sync, 0.0, 1.2)
    frame(sync, "wrist", 1.1)
    sync.add_rgb("scene", 1.0, "rgb")
    sync.add_depth("scene", 1.05, "depth")
    assert sync.match(now=1.1) is None
    assert sync.last_refusal == "scene: rgb at 1.000 s has no depth within slop 0.02 s"
    assert sync.counters("scene").dropped == 1


def test_a_frame_is_never_used_twice():
    sync = make()
    states(sync, 0.0, 1.2)
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    assert sync.match(now=1.0) is not None
    assert sync.match(now=1.0) is None
    frame(sync, "wrist", 1.1)  # only the wrist moves on: the scene's used frame must not be reused
    assert sync.match(now=1.1) is None
    frame(sync, "scene", 1.1)
    assert sync.match(now=1.1).reference == 1.1


def test_a_frame_arriving_again_after_use_is_not_matched_again_but_noted():
    sync = make()
    states(sync, 0.0, 1.2)
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    sync.match(now=1.0)
    frame(sync, "scene", 1.0)  # a re-sent frame (the lock-step bridge re-sends while it waits)
    assert sync.match(now=1.0) is None and not sync.take_resent()  # only once every camera re-sent
    frame(sync, "wrist", 1.0)
    assert sync.match(now=1.0) is None
    assert sync.take_resent() and not sync.take_resent()
    assert sync.counters("scene").dropped == 0 and sync.counters("scene").used == 1


def test_an_old_frame_arriving_late_is_dropped():
    sync = make()
    states(sync, 0.0, 1.2)
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    sync.match(now=1.0)
    frame(sync, "scene", 0.9)
    assert sync.counters("scene").dropped == 1 and not sync.take_resent()


def test_cameras_farther_apart_than_slop_are_refused_naming_the_late_camera():
    sync = make()
    states(sync, 0.0, 1.2)
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.05)
    assert sync.match(now=1.1) is None
    assert sync.last_refusal == "wrist: no rgb/depth pair within slop 0.02 s of scene at 1.000 s (nearest 1.050 s)"
    frame(sync, "scene", 1.05)  # the hopeless scene frame is gone: the next one matches
    assert sync.match(now=1.1).reference == 1.05


def test_the_nearest_frame_to_the_lagging_camera_is_chosen():
    sync = make()
    states(sync, 0.0, 1.2)
    for t in (1.000, 1.033, 1.067):
        frame(sync, "scene", t)
    frame(sync, "wrist", 1.040)
    matched = sync.match(now=1.1)
    assert matched.cameras["scene"].stamp == 1.033
    assert sync.counters("scene").dropped == 1  # 1.000 was passed over; 1.067 is kept for the next set


def test_a_stale_set_is_refused_and_names_the_camera():
    sync = make()
    states(sync, 0.0, 2.0)
    frame(sync, "scene", 1.2)
    frame(sync, "wrist", 1.2)
    assert sync.match(now=2.0) is None
    assert sync.last_refusal.startswith("scene: newest usable rgb/depth pair is 0.80 s old")


def test_missing_and_stale_streams_are_reported():
    sync = make()
    assert "wrist: no depth received yet" in sync.problems(now=0.0)
    assert "joint state: none received yet" in sync.problems(now=0.0)
    states(sync, 0.0, 2.0)
    frame(sync, "scene", 2.0)
    sync.add_rgb("wrist", 2.0, "rgb")
    sync.add_depth("wrist", 1.2, "depth")
    assert sync.problems(now=2.0) == ["wrist: newest depth is 0.80 s old (max_age_s 0.5)"]


def test_a_stopped_camera_stops_the_sets_and_they_resume_when_it_returns():
    sync = make()
    published = []
    for i in range(30):  # 10 Hz; the wrist is away from 1.0 s to 2.0 s
        t = round(i * 0.1, 3)
        states(sync, max(0.0, t - 0.095), t)
        frame(sync, "scene", t)
        if not 1.0 <= t < 2.0:
            frame(sync, "wrist", t)
        matched = sync.match(now=t)
        if matched:
            published.append(matched.reference)
        if t == 1.8:
            assert any(p.startswith("wrist: newest rgb is") for p in sync.problems(now=t))
    assert published == pytest.approx([round(i * 0.1, 3) for i in range(30) if not 1.0 <= i * 0.1 < 2.0])


def test_missing_joint_states_refuse_the_set():
    sync = make()
    states(sync, 0.0, 0.5)
    states(sync, 1.2, 1.3)  # a gap around 1.0 s
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    assert sync.match(now=1.3) is None
    assert sync.last_refusal == "joint state: none within slop 0.02 s of the camera set at 1.000 s (nearest 1.200 s)"


def test_a_set_waits_for_a_joint_state_still_on_its_way():
    sync = make()
    states(sync, 0.0, 0.95)  # the newest state is 50 ms older than the frames, beyond the slop
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    assert sync.match(now=1.0) is None and sync.last_refusal is None and sync.waiting_for_state
    sync.add_state(1.0, "late")
    assert sync.match(now=1.0).state == "late"


def test_with_a_zero_state_slop_a_set_waits_for_its_own_ticks_state_not_the_one_before():
    # Lock-step sim: frames carry a state tick's stamp; which of the two topics arrives first must not matter.
    sync = make(state_slop_s=1e-6)
    states(sync, 0.0, 0.995)  # the tick before the frames' is 5 ms off, within slop_s
    frame(sync, "scene", 1.0)
    frame(sync, "wrist", 1.0)
    assert sync.match(now=1.0) is None and sync.waiting_for_state
    sync.add_state(1.0, "own tick")
    assert sync.match(now=1.0).state == "own tick"


def test_frames_before_the_first_joint_state_wait_for_it():
    sync = make()
    frame(sync, "scene", 0.25)
    frame(sync, "wrist", 0.25)
    assert sync.match(now=0.25) is None and sync.last_refusal is None
    assert "joint state: none received yet" in sync.problems(now=0.25)
    sync.add_state(0.25, "first")
    assert sync.match(now=0.25).state == "first"


def test_the_rate_cap_skips_sets_that_come_too_soon():
    sync = make(rate_hz=10.0)
    states(sync, 0.0, 1.0)
    references = []
    for i in range(31):  # cameras at 30 Hz
        t = round(i / 30, 4)
        frame(sync, "scene", t)
        frame(sync, "wrist", t)
        matched = sync.match(now=t)
        if matched:
            references.append(matched.reference)
    assert len(references) == 11
    assert sync.counters("scene").skipped == 20 and sync.counters("scene").dropped == 0


def test_overflowing_buffers_count_as_drops():
    sync = make(frame_buffer=3)
    for i in range(5):
        sync.add_rgb("scene", i * 0.1, "rgb")
    assert sync.counters("scene").dropped == 2


def test_cameras_without_depth_match_on_colour_alone():
    sync = make(depth=False)
    states(sync, 0.0, 1.0)
    sync.add_rgb("scene", 1.0, "s")
    sync.add_rgb("wrist", 0.995, "w")
    matched = sync.match(now=1.0)
    assert matched.cameras["scene"].depth is None and matched.reference == pytest.approx(0.9975)
    with pytest.raises(ValueError, match="without depth"):
        sync.add_depth("scene", 1.0, "d")


def test_time_jumping_back_resets_the_buffers():
    sync = make()
    states(sync, 9.0, 10.0)
    frame(sync, "scene", 10.0)
    frame(sync, "wrist", 10.0)
    assert sync.match(now=10.0) is not None
    states(sync, 0.0, 0.1)  # the sim restarted
    frame(sync, "scene", 0.1)
    frame(sync, "wrist", 0.1)
    assert sync.resets == 1 and sync.match(now=0.1).reference == 0.1


def test_unknown_camera_and_bad_settings_are_refused():
    with pytest.raises(ValueError, match="unknown camera 'top'"):
        make().add_rgb("top", 0.0, "x")
    with pytest.raises(ValueError, match="must be positive"):
        make(slop_s=0.0)


def test_depth_arriving_frames_ahead_of_its_colour_still_pairs():
    # Colour and depth are separate topics: a loaded subscriber may take two depth frames before the
    # colour frame they belong with. Every one of those frame sets must still match.
    sync = make()
    states(sync, 0.0, 1.2)
    for t in (1.0, 1.033):
        frame(sync, "wrist", t)
    sync.add_depth("scene", 1.0, "scene-depth@1.000")
    sync.add_depth("scene", 1.033, "scene-depth@1.033")
    assert sync.match(now=1.1) is None  # no scene colour yet
    sync.add_rgb("scene", 1.0, "scene-rgb@1.000")
    first = sync.match(now=1.1)
    sync.add_rgb("scene", 1.033, "scene-rgb@1.033")
    second = sync.match(now=1.1)
    assert first.cameras["scene"].depth == "scene-depth@1.000" and second.cameras["scene"].depth == "scene-depth@1.033"
    assert sync.refusals == 0 and sync.counters("scene").dropped == 0
