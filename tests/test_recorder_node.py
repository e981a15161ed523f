"""The recorder executable: episodes started and stopped by service, bags complete after SIGINT/SIGTERM,
readable up to the last flush after SIGKILL."""

from __future__ import annotations

import json
import resource
import signal
from pathlib import Path

import pytest
from rclpy.qos import qos_profile_sensor_data
from ros_helpers import spin_until, wait_for_node
from sensor_msgs.msg import CameraInfo, Image, JointState
from ssm_vla.data import open_episode
from ssm_vla_msgs.msg import CameraFrame, Observation
from ssm_vla_msgs.srv import StartRecording, StopRecording
from ssm_vla_policy.ament import find_executable

pytestmark = pytest.mark.ros
FLUSH_S = 0.2


def start_recorder(processes, ros_node, output_dir, *params):
    args = [find_executable("ssm_vla_policy", "recorder"), "--ros-args", "-p", f"output_dir:={output_dir}",
            "-p", f"flush_period_s:={FLUSH_S}"]
    for p in params:
        args += ["-p", p]
    proc = processes.start(args)
    assert wait_for_node(ros_node, "recorder"), proc.communicate(timeout=5)
    return proc


def call(ros_node, type_, name, request, timeout_s=10.0):
    client = ros_node.create_client(type_, name)
    try:
        assert spin_until(ros_node, client.service_is_ready, timeout_s), f"{name} never appeared"
        future = client.call_async(request)
        assert spin_until(ros_node, future.done, timeout_s), f"{name}: no response"
        return future.result()
    finally:
        ros_node.destroy_client(client)


def start_request(**changes):
    fields = {"tasks": ["put_ball_in_box"], "instructions": ["put the ball in the box"], "seed": 11,
              "variant": "B", "source": "scripted_expert", "action_space": "ee_delta@1", "control_period_s": 0.1,
              "extra_json": json.dumps({"note": "test"})} | changes
    return StartRecording.Request(**fields)


def observation(i: int) -> Observation:
    info = CameraInfo(width=8, height=6, distortion_model="plumb_bob", d=[0.0] * 5,
                      k=[40.0, 0.0, 4.0, 0.0, 40.0, 3.0, 0.0, 0.0, 1.0])
    info.header.frame_id = "scene_camera_optical_frame"
    frame = CameraFrame(name="scene", rgb=Image(width=8, height=6, encoding="rgb8", step=24, data=bytes([i % 256]) * 144),
                        depth=Image(width=8, height=6, encoding="32FC1", step=32, data=bytes(192)), info=info)
    msg = Observation(cameras=[frame], joint_state=JointState(name=["joint1"], position=[0.01 * i]))
    msg.header.stamp.sec, msg.header.frame_id = 1000 + i, "base_link"
    return msg


class Publishers:
    def __init__(self, ros_node):
        self.node = ros_node
        self.joints = ros_node.create_publisher(JointState, "joint_states_single", 100)
        self.observations = ros_node.create_publisher(Observation, "observation", 10)
        assert spin_until(ros_node, lambda: self.joints.get_subscription_count() and
                          self.observations.get_subscription_count(), 20), "recorder never subscribed"
        self.sent = 0

    def publish(self, steps: int, period_s: float = 0.01) -> None:
        for _ in range(steps):
            i = self.sent
            state = JointState(name=["joint1"], position=[0.01 * i])
            state.header.stamp.sec = 1000 + i
            self.joints.publish(state)
            if i % 5 == 0:
                self.observations.publish(observation(i))
            self.sent += 1
            spin_until(self.node, lambda: False, period_s, period_s=period_s)


def test_an_episode_is_recorded_between_start_and_stop_with_its_metadata(processes, ros_node, tmp_path):
    start_recorder(processes, ros_node, tmp_path)
    pubs = Publishers(ros_node)
    pubs.publish(10)  # before the start: not recorded
    spin_until(ros_node, lambda: False, 1.0)  # delivered (and dropped) while idle, even on a loaded machine
    started = call(ros_node, StartRecording, "start_recording", start_request())
    assert started.success, started.message
    before = pubs.sent
    pubs.publish(50)
    spin_until(ros_node, lambda: False, 0.5)
    stopped = call(ros_node, StopRecording, "stop_recording", StopRecording.Request(
        outcome=StopRecording.Request.OUTCOME_SUCCESS))
    assert stopped.success and stopped.bag_path == started.bag_path
    episode = open_episode(stopped.bag_path)
    assert episode.state == "complete"
    assert episode.topics["/joint_states_single"].count == pubs.sent - before == 50
    assert episode.topics["/observation"].count == 10
    stamps = [m.header.stamp.sec for _, _, m in episode.messages(["/joint_states_single"])]
    assert stamps == list(range(1000 + before, 1000 + pubs.sent))
    meta = episode.metadata
    assert (meta.tasks, meta.seed, meta.variant, meta.success, meta.extra) == (
        ["put_ball_in_box"], 11, "B", True, {"note": "test"})
    assert meta.cameras["scene"].width == 8 and meta.cameras["scene"].k[0] == 40.0
    assert stopped.messages_written == sum(t.count for t in episode.topics.values())


def test_the_calibration_is_the_recorded_observations_not_the_raw_cameras(processes, ros_node, tmp_path):
    start_recorder(processes, ros_node, tmp_path)
    raw = ros_node.create_publisher(CameraInfo, "cameras/scene/color/camera_info", qos_profile_sensor_data)
    pubs = Publishers(ros_node)
    for _ in range(20):  # the driver's full-size calibration; camera ingest resizes to 8x6
        raw.publish(CameraInfo(width=128, height=128, k=[100.0, 0, 64, 0, 100.0, 64, 0, 0, 1]))
        spin_until(ros_node, lambda: False, 0.02)
    assert call(ros_node, StartRecording, "start_recording", start_request()).success
    pubs.publish(20)
    stopped = call(ros_node, StopRecording, "stop_recording", StopRecording.Request())
    calibration = open_episode(stopped.bag_path).metadata.cameras["scene"]
    assert (calibration.width, calibration.height, calibration.k[0]) == (8, 6, 40.0)


def test_bags_are_named_by_episode_number_task_and_seed(processes, ros_node, tmp_path):
    start_recorder(processes, ros_node, tmp_path)
    paths = []
    for seed in (4, 5):
        paths.append(call(ros_node, StartRecording, "start_recording", start_request(seed=seed)).bag_path)
        call(ros_node, StopRecording, "stop_recording", StopRecording.Request())
    assert [p.rsplit("/", 1)[1].split("_")[1] for p in paths] == ["00000", "00001"]
    assert paths[0].endswith("_put_ball_in_box_s4") and paths[1].endswith("_put_ball_in_box_s5")


def test_a_second_start_and_a_stop_while_idle_are_refused(processes, ros_node, tmp_path):
    start_recorder(processes, ros_node, tmp_path)
    stop = call(ros_node, StopRecording, "stop_recording", StopRecording.Request())
    assert not stop.success and stop.message == "not recording"
    assert call(ros_node, StartRecording, "start_recording", start_request()).success
    again = call(ros_node, StartRecording, "start_recording", start_request())
    assert not again.success and "already recording" in again.message


def test_a_start_without_tasks_is_refused_with_the_reason(processes, ros_node, tmp_path):
    start_recorder(processes, ros_node, tmp_path)
    refused = call(ros_node, StartRecording, "start_recording", start_request(tasks=[]))
    assert not refused.success and "tasks is empty" in refused.message
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_termination_signal_closes_the_bag_completely(processes, ros_node, tmp_path, sig):
    proc = start_recorder(processes, ros_node, tmp_path)
    pubs = Publishers(ros_node)
    path = call(ros_node, StartRecording, "start_recording", start_request()).bag_path
    pubs.publish(30)
    spin_until(ros_node, lambda: False, 0.3)
    proc.send_signal(sig)
    assert proc.wait(15) == 0
    episode = open_episode(path)
    assert episode.state == "complete"
    assert episode.topics["/joint_states_single"].count == 30
    assert episode.metadata.extra["ended_by"] == "recorder shutdown during the episode"


def test_after_sigkill_everything_up_to_the_last_flush_reads_back_and_the_loss_is_reported(
        processes, ros_node, tmp_path):
    proc = start_recorder(processes, ros_node, tmp_path)
    pubs = Publishers(ros_node)
    path = call(ros_node, StartRecording, "start_recording", start_request()).bag_path
    pubs.publish(40)
    spin_until(ros_node, lambda: False, 4 * FLUSH_S)  # at least one flush after the last message
    proc.kill()
    proc.wait(10)
    episode = open_episode(path)
    assert episode.state == "interrupted"
    assert episode.topics["/joint_states_single"].count == 40
    assert [m.header.stamp.sec for _, _, m in episode.messages(["/joint_states_single"])] == list(range(1000, 1040))
    text = episode.recovery.describe(path)
    assert "recording was interrupted (no metadata.yaml)" in text and "all of them recovered" in text
    assert f"at most {FLUSH_S:g} s of messages" in text


def fill_disk_mid_episode(processes, ros_node, tmp_path):
    """A recording whose disk fills after 40 steps: the recorder's files may grow only 4 kB past that."""
    proc = start_recorder(processes, ros_node, tmp_path)
    pubs = Publishers(ros_node)
    path = Path(call(ros_node, StartRecording, "start_recording", start_request()).bag_path)
    pubs.publish(40)
    spin_until(ros_node, lambda: False, 4 * FLUSH_S)
    size = (path / f"{path.name}.mcap").stat().st_size
    resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (size + 4096, resource.RLIM_INFINITY))
    pubs.publish(200)
    spin_until(ros_node, lambda: False, 4 * FLUSH_S)
    return proc, path


def test_a_full_disk_ends_the_episode_bag_readable_up_to_the_last_flush(processes, ros_node, tmp_path):
    _, path = fill_disk_mid_episode(processes, ros_node, tmp_path)
    episode = open_episode(path)
    assert episode.recovery.reason == f"recording failed: File too large writing {path.name}.mcap (no metadata.yaml)"
    stamps = [m.header.stamp.sec for _, _, m in episode.messages(["/joint_states_single"])]
    assert stamps[:40] == list(range(1000, 1040)) and stamps == list(range(1000, 1000 + len(stamps)))


def test_a_full_disk_is_reported_by_stop_recording_and_the_recorder_stays_up(processes, ros_node, tmp_path):
    proc, path = fill_disk_mid_episode(processes, ros_node, tmp_path)
    stopped = call(ros_node, StopRecording, "stop_recording", StopRecording.Request(outcome=1))
    assert not stopped.success and stopped.bag_path == str(path)
    assert "the recording had failed" in stopped.message and "File too large" in stopped.message
    assert proc.poll() is None
    assert call(ros_node, StartRecording, "start_recording", start_request()).success  # a new file fits again


def test_an_unknown_compression_exits_with_a_one_line_error(processes, tmp_path):
    proc = processes.start([find_executable("ssm_vla_policy", "recorder"), "--ros-args",
                            "-p", "compression:=lzma"])
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2 and "parameter compression must be one of 'none', 'zstd'" in err

