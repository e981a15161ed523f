"""Episode bags without ROS: write, read back, recover interrupted recordings, reject bad input by name.

Messages are serialised with rosbags' typestore (real CDR, as rclpy's raw subscriptions deliver it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import resource
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from ssm_vla.data import (
    BagError,
    CameraCalibration,
    EpisodeBagWriter,
    EpisodeMetadata,
    check_episode,
    load_typestore,
    make_qos,
    open_episode,
    open_episodes,
    read_sidecar,
    repair_episode,
)
from ssm_vla.data.episode_metadata import METADATA_KEY
from ssm_vla.images import decode_color

REPO = Path(__file__).resolve().parents[1]
MSG_DIR = REPO / "ros2_ws" / "src" / "ssm_vla_msgs" / "msg"
STORE = load_typestore([MSG_DIR])
T = STORE.types
OBS, JOINTS, IMAGE = "ssm_vla_msgs/msg/Observation", "sensor_msgs/msg/JointState", "sensor_msgs/msg/Image"
RGB_TOPIC = "cameras/scene/color/image_raw"
T0 = 1_700_000_000_000_000_000


def header(ns: int, frame: str = "base_link"):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=frame)


def image(ns: int, width: int, height: int, encoding: str, fill: int = 0):
    bpp = {"rgb8": 3, "bgr8": 3, "32FC1": 4}[encoding]
    data = np.full(width * height * bpp, fill % 256, dtype=np.uint8)
    return T[IMAGE](header=header(ns, "scene_camera_optical_frame"), height=height, width=width, encoding=encoding,
                    is_bigendian=0, step=width * bpp, data=data)


def camera_info(ns: int, width: int, height: int):
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(ns, "scene_camera_optical_frame"), height=height, width=width, distortion_model="plumb_bob",
        d=np.zeros(5), k=np.array([50.0, 0, width / 2, 0, 50.0, height / 2, 0, 0, 1]), r=np.eye(3).ravel(),
        p=np.zeros(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def observation(ns: int, i: int, size=(8, 6), depth_size=None):
    width, height = size
    dwidth, dheight = depth_size or size
    frame = T["ssm_vla_msgs/msg/CameraFrame"](
        name="scene", rgb=image(ns, width, height, "rgb8", i), depth=image(ns, dwidth, dheight, "32FC1"),
        info=camera_info(ns, width, height))
    return T[OBS](
        header=header(ns), cameras=[frame], joint_state=joint_state(ns, i),
        ee_pose=T["geometry_msgs/msg/PoseStamped"](header=header(ns), pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.1, y=0.0, z=0.2),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))),
        instruction="put the ball in the box", sync_skew_s=0.001)


def joint_state(ns: int, i: int):
    return T[JOINTS](header=header(ns), name=["joint1", "gripper"], position=np.array([0.001 * i, 0.03]),
                     velocity=np.zeros(2), effort=np.zeros(0))


def cdr(msg, msgtype: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def metadata(**changes) -> EpisodeMetadata:
    base = {"tasks": ["put_ball_in_box"], "instructions": ["put the ball in the box"], "source": "scripted_expert",
            "seed": 3, "variant": "A", "action_space": "ee_delta@1", "control_period_s": 0.1, "started_ns": T0}
    return EpisodeMetadata(**(base | changes))


def new_writer(path: Path, **kwargs) -> EpisodeBagWriter:
    writer = EpisodeBagWriter(path, metadata(), STORE, **kwargs)
    writer.add_topic("observation", OBS, [make_qos(depth=10)])
    writer.add_topic("joint_states_single", JOINTS, [make_qos(depth=100)])
    return writer


def write_steps(writer: EpisodeBagWriter, first: int, count: int, obs_size=(8, 6), depth_size=None) -> None:
    """count steps of 4 joint states and 1 observation each, 10 ms apart."""
    for i in range(first, first + count):
        ns = T0 + i * 10_000_000
        for k in range(4):
            writer.write("joint_states_single", ns + k, cdr(joint_state(ns + k, i), JOINTS))
        writer.write("observation", ns + 5, cdr(observation(ns, i, obs_size, depth_size), OBS))


def recorded_bag(path: Path, steps: int = 20, **kwargs) -> Path:
    writer = new_writer(path, **kwargs)
    write_steps(writer, 0, steps)
    writer.close(success=True, ended_ns=T0 + steps * 10_000_000)
    return path


def file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ---------------------------------------------------------------------------------------------- round trip

def test_messages_come_back_with_their_stamps_and_contents(tmp_path):
    episode = open_episode(recorded_bag(tmp_path / "ep", steps=5))
    assert episode.state == "complete" and episode.recovery is None
    messages = list(episode.messages())
    assert len(messages) == 25
    _, stamp, msg = [m for m in messages if m[0] == "observation"][2]
    assert stamp == T0 + 2 * 10_000_000 + 5
    assert msg.cameras[0].rgb.encoding == "rgb8" and bytes(msg.cameras[0].rgb.data) == bytes([2] * 8 * 6 * 3)
    assert msg.joint_state.position[0] == pytest.approx(0.002)


def test_topics_list_type_and_count(tmp_path):
    episode = open_episode(recorded_bag(tmp_path / "ep", steps=5))
    assert {t: (i.type, i.count) for t, i in episode.topics.items()} == {
        "observation": (OBS, 5), "joint_states_single": (JOINTS, 20)}


def test_messages_can_be_restricted_to_some_topics(tmp_path):
    episode = open_episode(recorded_bag(tmp_path / "ep", steps=5))
    assert {topic for topic, _, _ in episode.messages(["observation"])} == {"observation"}


def test_metadata_is_in_custom_data_and_in_the_sidecar(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=3)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    from_yaml = EpisodeMetadata.from_json(info["custom_data"][METADATA_KEY])
    sidecar = read_sidecar(path)
    assert from_yaml.success is True and from_yaml.seed == 3
    assert EpisodeMetadata.from_dict(sidecar["metadata"]) == from_yaml == open_episode(path).metadata
    assert sidecar["state"] == "complete"
    assert sidecar["flushed"]["topics"] == {"observation": 3, "joint_states_single": 12}


def test_sidecar_says_recording_while_the_bag_is_open(tmp_path):
    writer = new_writer(tmp_path / "ep")
    assert read_sidecar(tmp_path / "ep")["state"] == "recording"
    assert read_sidecar(tmp_path / "ep")["metadata"]["success"] is None
    writer.close()


def test_bag_is_version_9_mcap_with_offered_qos_and_rosidl_type_hashes(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=2)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]}
    qos = topics["joint_states_single"]["offered_qos_profiles"]
    assert qos[0]["reliability"] == "reliable" and qos[0]["depth"] == 100
    # The hash rosidl generated for our interface package: `ros2 bag play` matches types by it.
    rosidl = json.loads((REPO / ".venv/share/ssm_vla_msgs/msg/Observation.json").read_text())["type_hashes"]
    assert topics["observation"]["type_description_hash"] == next(
        h["hash_string"] for h in rosidl if h["type_name"] == OBS)


def test_the_official_mcap_reader_reads_the_bag(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=4)
    with (path / "ep.mcap").open("rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        topics = [channel.topic for _, channel, _ in reader.iter_messages()]
    assert summary.statistics.message_count == 20
    assert {s.name: s.encoding for s in summary.schemas.values()} == {OBS: "ros2msg", JOINTS: "ros2msg"}
    assert topics.count("observation") == 4


def test_zstd_chunk_compression_reads_back_the_same(tmp_path):
    plain = [(t, s) for t, s, _ in open_episode(recorded_bag(tmp_path / "a", steps=5)).messages()]
    packed = open_episode(recorded_bag(tmp_path / "b", steps=5, compression="zstd"))
    assert [(t, s) for t, s, _ in packed.messages()] == plain
    assert (tmp_path / "b" / "b.mcap").stat().st_size < (tmp_path / "a" / "a.mcap").stat().st_size


# ------------------------------------------------------------------------------------------------ writer

def test_an_existing_bag_is_never_overwritten(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=1)
    before = file_digest(path / "ep.mcap")
    with pytest.raises(BagError, match="exists already"):
        new_writer(path)
    assert file_digest(path / "ep.mcap") == before


def test_unknown_message_type_is_refused_naming_the_topic(tmp_path):
    writer = new_writer(tmp_path / "ep")
    with pytest.raises(BagError, match=r"topic odd: unknown message type 'odd_msgs/msg/Odd'"):
        writer.add_topic("odd", "odd_msgs/msg/Odd")
    writer.close()


def test_writing_to_a_topic_never_added_is_refused(tmp_path):
    writer = new_writer(tmp_path / "ep")
    with pytest.raises(BagError, match="topic other: not added"):
        writer.write("other", T0, b"\x00\x01\x00\x00")
    writer.close()


def test_unknown_compression_is_refused(tmp_path):
    with pytest.raises(BagError, match="unknown compression 'lzma'"):
        EpisodeBagWriter(tmp_path / "ep", metadata(), STORE, compression="lzma")


def test_a_message_directory_without_definitions_is_refused(tmp_path):
    with pytest.raises(BagError, match="no .msg files"):
        load_typestore([tmp_path])


# ----------------------------------------------------------------------------- interrupted and damaged

def killed_recording(path: Path, flushed_steps: int, unflushed_steps: int) -> EpisodeBagWriter:
    """A recording whose writer stops existing after a flush: what a SIGKILL leaves on disk."""
    writer = new_writer(path, flush_period_s=3600)
    write_steps(writer, 0, flushed_steps)
    writer.flush()
    write_steps(writer, flushed_steps, unflushed_steps)  # stays in the writer's pending chunk
    return writer


def test_interrupted_recording_reads_back_everything_up_to_the_last_flush(tmp_path):
    writer = killed_recording(tmp_path / "ep", flushed_steps=10, unflushed_steps=3)
    episode = open_episode(tmp_path / "ep")
    assert episode.state == "interrupted"
    assert {t: i.count for t, i in episode.topics.items()} == {"observation": 10, "joint_states_single": 40}
    assert sum(1 for _ in episode.messages()) == 50
    assert episode.metadata.success is None
    writer.close()


def test_interrupted_recording_report_says_what_was_read_and_what_is_lost(tmp_path):
    writer = killed_recording(tmp_path / "ep", flushed_steps=10, unflushed_steps=3)
    text = open_episode(tmp_path / "ep").recovery.describe(tmp_path / "ep")
    assert text.startswith(f"{tmp_path / 'ep'}: recording was interrupted (no metadata.yaml)")
    assert "recovered 50 messages up to t=0.1 s" in text
    assert "the recorder's last flush listed 50, all of them recovered" in text
    assert "whatever arrived after the last flush (at most 3600 s of messages) is lost" in text
    writer.close()


def cut_copy(source: Path, destination: Path, keep_bytes: int, keep_metadata: bool) -> Path:
    shutil.copytree(source, destination)
    mcap = destination / f"{source.name}.mcap"
    (destination / f"{destination.name}.mcap").write_bytes(mcap.read_bytes()[:keep_bytes])
    mcap.unlink()
    for name in ("metadata.yaml", "episode.json"):  # the copy names its own storage file
        text = (destination / name).read_text().replace(f"{source.name}.mcap", f"{destination.name}.mcap")
        (destination / name).write_text(text)
    if not keep_metadata:
        (destination / "metadata.yaml").unlink()
    return destination


def chunked_bag(path: Path, chunks: int = 4, steps_per_chunk: int = 100) -> Path:
    writer = new_writer(path, flush_period_s=3600)
    for c in range(chunks):
        write_steps(writer, c * steps_per_chunk, steps_per_chunk)
        writer.flush()  # each flush closes a chunk
    writer.close(success=True)
    return path


def chunk_offsets(mcap: Path) -> list[int]:
    with mcap.open("rb") as handle:
        return sorted(c.chunk_start_offset for c in make_reader(handle).get_summary().chunk_indexes)


def test_bag_cut_inside_a_chunk_keeps_the_chunks_before_and_counts_the_lost(tmp_path):
    source = chunked_bag(tmp_path / "ep")
    offsets = chunk_offsets(source / "ep.mcap")
    assert len(offsets) == 4
    cut = cut_copy(source, tmp_path / "cut", offsets[2] + 1000, keep_metadata=False)
    episode = open_episode(cut)
    recovery = episode.recovery
    assert episode.state == "interrupted"
    assert recovery.valid_bytes == offsets[2]  # chunk 2 and its message indexes end where chunk 3 starts
    assert not recovery.ended_cleanly
    assert recovery.messages == sum(1 for _ in episode.messages()) > 0
    assert sum(recovery.lost.values()) == 2000 - recovery.messages
    assert f"usable up to byte {recovery.valid_bytes} of {offsets[2] + 1000}" in recovery.describe(cut)


def test_finished_bag_with_a_broken_file_is_read_by_scanning_and_reported_damaged(tmp_path):
    source = chunked_bag(tmp_path / "ep")
    offsets = chunk_offsets(source / "ep.mcap")
    cut = cut_copy(source, tmp_path / "cut", offsets[1] + 10, keep_metadata=True)
    episode = open_episode(cut)
    assert episode.state == "damaged"
    text = episode.recovery.describe(cut)
    assert "cut.mcap is unreadable although metadata.yaml says the recording finished" in text
    assert "metadata.yaml listed 2000" in text and "of those are lost" in text


def test_repair_writes_a_complete_copy_and_leaves_the_original_alone(tmp_path):
    writer = killed_recording(tmp_path / "ep", flushed_steps=6, unflushed_steps=2)
    before = file_digest(tmp_path / "ep" / "ep.mcap")
    repaired = repair_episode(tmp_path / "ep")
    assert repaired == tmp_path / "ep.repaired"
    episode = open_episode(repaired)
    assert episode.state == "complete"
    assert {t: i.count for t, i in episode.topics.items()} == {"observation": 6, "joint_states_single": 24}
    assert episode.metadata.extra["repaired_from"] == str(tmp_path / "ep")
    assert "recording was interrupted" in episode.metadata.extra["recovery"]
    assert file_digest(tmp_path / "ep" / "ep.mcap") == before and not (tmp_path / "ep" / "metadata.yaml").exists()
    writer.close()


def test_repairing_a_complete_bag_is_refused(tmp_path):
    with pytest.raises(BagError, match="is complete: nothing to repair"):
        repair_episode(recorded_bag(tmp_path / "ep", steps=1))


# ------------------------------------------------------------------------------------------- disk full

@contextlib.contextmanager
def file_size_limit(max_bytes: int):
    """No file of this process may grow past max_bytes (RLIMIT_FSIZE): a full disk, as one file meets it."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def fill_until_refused(writer: EpisodeBagWriter, max_bytes: int, flush_every: int = 5) -> BagError:
    with file_size_limit(max_bytes):
        for step in range(100_000):
            try:
                write_steps(writer, step, 1, obs_size=(64, 48))
                if step % flush_every == 0:
                    writer.flush()
            except BagError as exc:
                return exc
    raise AssertionError("the writer never refused")


def test_a_write_failing_for_lack_of_space_is_a_bag_error_naming_the_bag_and_cause(tmp_path):
    writer = new_writer(tmp_path / "ep", flush_period_s=3600)
    error = fill_until_refused(writer, 300_000)
    assert str(error).startswith(str(tmp_path / "ep"))
    assert "recording failed: File too large writing ep.mcap" in str(error)


def test_after_a_failed_write_the_bag_takes_nothing_more(tmp_path):
    writer = new_writer(tmp_path / "ep", flush_period_s=3600)
    fill_until_refused(writer, 300_000)
    size = (tmp_path / "ep" / "ep.mcap").stat().st_size
    with pytest.raises(BagError, match="not writable since an earlier write failed"):
        write_steps(writer, 0, 1)
    with pytest.raises(BagError, match="not writable"):
        writer.close(success=True)
    assert (tmp_path / "ep" / "ep.mcap").stat().st_size == size
    assert not (tmp_path / "ep" / "metadata.yaml").exists()  # it would claim a complete bag


def test_a_failed_recording_reads_back_up_to_its_last_flush_and_says_why_it_ended(tmp_path):
    writer = new_writer(tmp_path / "ep", flush_period_s=3600)
    fill_until_refused(writer, 300_000)
    flushed = read_sidecar(tmp_path / "ep")["flushed"]["messages"]
    episode = open_episode(tmp_path / "ep")
    assert episode.state == "interrupted"
    assert episode.recovery.reason == "recording failed: File too large writing ep.mcap (no metadata.yaml)"
    assert episode.recovery.messages >= flushed > 0
    assert sum(1 for _ in episode.messages()) == episode.recovery.messages


# ------------------------------------------------------------------------------------------- bad input

def test_corrupt_file_is_named(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=3)
    (path / "ep.mcap").write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(BagError, match=r"ep: .*ep.mcap .*holds no complete record"):
        open_episode(path)


def test_empty_file_is_named(tmp_path):
    path = recorded_bag(tmp_path / "ep", steps=3)
    (path / "ep.mcap").write_bytes(b"")
    with pytest.raises(BagError, match=r"ep: the storage file ep.mcap is empty"):
        open_episode(path)


def test_directory_without_a_bag_is_named(tmp_path):
    (tmp_path / "nothing").mkdir()
    with pytest.raises(BagError, match="nothing: no episode metadata"):
        open_episode(tmp_path / "nothing")


def test_missing_topic_is_named(tmp_path):
    episode = open_episode(recorded_bag(tmp_path / "ep", steps=2))
    problems = check_episode(episode, required_topics=["observation", "action_chunk"])
    assert [str(p) for p in problems] == [f"{tmp_path / 'ep'}: topic action_chunk: missing: not recorded"]
    with pytest.raises(BagError, match="topic action_chunk: not in the bag"):
        list(episode.messages(["action_chunk"]))


def test_a_topic_with_no_messages_counts_as_missing(tmp_path):
    writer = new_writer(tmp_path / "ep")
    writer.add_topic("action_chunk", "ssm_vla_msgs/msg/ActionChunk")
    write_steps(writer, 0, 2)
    writer.close()
    problems = check_episode(open_episode(tmp_path / "ep"), required_topics=["action_chunk"])
    assert [p.topic for p in problems] == ["action_chunk"] and "no messages" in problems[0].problem


def test_wrong_encoding_on_a_camera_topic_is_named(tmp_path):
    writer = new_writer(tmp_path / "ep")
    writer.add_topic(RGB_TOPIC, IMAGE)
    writer.write(RGB_TOPIC, T0, cdr(image(T0, 8, 6, "bgr8"), IMAGE))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    assert problem.topic == RGB_TOPIC and "encoding 'bgr8', expected 'rgb8'" in problem.problem


def test_an_image_whose_data_does_not_fit_its_size_is_named_as_the_decoder_refuses_it(tmp_path):
    short = image(T0, 8, 6, "rgb8")
    short.data = short.data[:-1]
    writer = new_writer(tmp_path / "ep")
    writer.add_topic(RGB_TOPIC, IMAGE)
    writer.write(RGB_TOPIC, T0, cdr(short, IMAGE))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    with pytest.raises(ValueError) as refused:
        decode_color(short, RGB_TOPIC)
    assert problem.topic == RGB_TOPIC and "rgb8 6x8 with step 24 needs 144 bytes, data has 143" in problem.problem
    assert str(refused.value).endswith("rgb8 6x8 with step 24 needs 144 bytes, data has 143")


def test_depth_of_another_size_than_colour_is_named(tmp_path):
    writer = new_writer(tmp_path / "ep")
    write_steps(writer, 0, 3, obs_size=(8, 6), depth_size=(4, 3))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    assert problem.topic == "observation"
    assert "depth not registered to colour (scene): 3 message(s), first depth 4x3 vs rgb 8x6" in problem.problem


def test_image_size_changing_mid_episode_is_named(tmp_path):
    writer = new_writer(tmp_path / "ep")
    write_steps(writer, 0, 2, obs_size=(8, 6))
    write_steps(writer, 2, 2, obs_size=(16, 12))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    assert "image size changes (scene)" in problem.problem and "16x12 after 8x6" in problem.problem


def test_image_size_disagreeing_with_the_calibration_is_named(tmp_path):
    calibration = CameraCalibration(640, 480, [1.0] * 9, [], "plumb_bob", "scene_camera_optical_frame")
    writer = EpisodeBagWriter(tmp_path / "ep", metadata(cameras={"scene": calibration}), STORE)
    writer.add_topic("observation", OBS)
    writer.write("observation", T0, cdr(observation(T0, 0), OBS))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    assert "differs from the calibration (scene)" in problem.problem and "8x6 vs 640x480" in problem.problem


def test_header_stamps_going_backwards_are_named(tmp_path):
    writer = new_writer(tmp_path / "ep")
    for i, ns in enumerate([T0, T0 + 20_000_000, T0 + 10_000_000]):
        writer.write("joint_states_single", T0 + i, cdr(joint_state(ns, i), JOINTS))
    writer.close()
    [problem] = check_episode(open_episode(tmp_path / "ep"))
    assert problem.topic == "joint_states_single" and problem.problem.startswith("header stamps go backwards")


def test_receive_stamps_going_backwards_in_file_order_are_named(tmp_path):
    # A finished bag is read in stamp order (rosbags sorts), where this shows as header stamps going
    # backwards; an interrupted one is read in file order, where the receive stamps themselves do.
    writer = new_writer(tmp_path / "ep")
    for i, ns in enumerate([T0, T0 + 20_000_000, T0 + 10_000_000]):
        writer.write("joint_states_single", ns, cdr(joint_state(T0 + i, i), JOINTS))
    writer.flush()
    problems = check_episode(open_episode(tmp_path / "ep"))
    assert [(p.topic, p.problem.split(":")[0]) for p in problems] == [
        ("joint_states_single", "receive stamps go backwards")]
    writer.close()


def test_good_episodes_are_kept_when_others_are_bad(tmp_path):
    good = [recorded_bag(tmp_path / f"good{i}", steps=2) for i in range(2)]
    corrupt = recorded_bag(tmp_path / "corrupt", steps=2)
    (corrupt / "corrupt.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    mismatched = new_writer(tmp_path / "mismatched")
    write_steps(mismatched, 0, 2, depth_size=(4, 3))
    mismatched.close()
    result = open_episodes([good[0], corrupt, tmp_path / "mismatched", good[1]], required_topics=["observation"])
    assert [e.path for e in result.good] == good
    assert sorted(Path(p.bag).name for p in result.rejected) == ["corrupt", "mismatched"]
