"""The camera_ingest executable against a small camera-driver stand-in in the test process."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String

from ros_helpers import spin_until
from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK, camera_topic
from ssm_vla_msgs.msg import Observation
from ssm_vla_msgs.srv import SetInstruction
from ssm_vla_policy.ament import find_executable

pytestmark = pytest.mark.ros
INGEST = find_executable("ssm_vla_policy", "camera_ingest")
W, H = 64, 48  # camera size; the observations are 32x32 (a centred 48x48 crop, halved)


def stamp_of(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class FakeDrivers:
    """Joint states at 200 Hz; scene (rgb8 + 16UC1 mm) and wrist (bgr8 + 32FC1 m) at 10 Hz, stamped
    with a joint-state tick, as the sim bridge does."""

    def __init__(self, node):
        self.node = node
        self.running = {"scene": True, "wrist": True}
        self.state_pub = node.create_publisher(JointState, DRIVER.joint_states, 50)
        self.pubs = {c: {s: node.create_publisher(CameraInfo if s == "rgb_info" else Image, camera_topic(c, s),
                                                  qos_profile_sensor_data) for s in ("rgb", "depth", "rgb_info")}
                     for c in ("scene", "wrist")}
        self.state_stamps: list[float] = []
        self.ticks = 0
        self.last_stamp = None
        node.create_timer(0.005, self._tick)

    def _tick(self) -> None:
        now = self.node.get_clock().now().to_msg()
        state = JointState(name=list(DRIVER_JOINT_NAMES), position=[0.0] * 6 + [0.02])
        state.header.stamp = now
        self.state_pub.publish(state)
        self.state_stamps.append(stamp_of(state))
        self.ticks += 1
        if self.ticks % 20 == 0:
            for camera, running in self.running.items():
                if running:
                    self._frame(camera, state.header)

    def _frame(self, camera: str, header) -> None:
        frame_id = f"{camera}_camera_optical_frame"
        if camera == "scene":
            rgb = Image(height=H, width=W, encoding="rgb8", step=3 * W, data=np.full((H, W, 3), (10, 20, 30), np.uint8)
                        .tobytes())
            depth = Image(height=H, width=W, encoding="16UC1", step=2 * W, data=np.full((H, W), 1500, "<u2").tobytes())
        else:
            rgb = Image(height=H, width=W, encoding="bgr8", step=3 * W, data=np.full((H, W, 3), (30, 20, 10), np.uint8)
                        .tobytes())
            depth = Image(height=H, width=W, encoding="32FC1", step=4 * W, data=np.full((H, W), 0.8, "<f4").tobytes())
        info = CameraInfo(height=H, width=W, k=[50.0, 0, 31.5, 0, 50.0, 23.5, 0, 0, 1],
                          p=[50.0, 0, 31.5, 0, 0, 50.0, 23.5, 0, 0, 0, 1, 0])
        for msg in (rgb, depth, info):
            msg.header.stamp, msg.header.frame_id = header.stamp, frame_id
        for stream, msg in (("rgb_info", info), ("rgb", rgb), ("depth", depth)):
            self.pubs[camera][stream].publish(msg)


@pytest.fixture
def graph(processes, ros_node):
    drivers = FakeDrivers(ros_node)
    observations: list[Observation] = []
    diagnostics: list[DiagnosticArray] = []
    ros_node.create_subscription(Observation, STACK.observation, observations.append, 10)
    ros_node.create_subscription(DiagnosticArray, STACK.diagnostics, diagnostics.append, 10)
    proc = processes.start([INGEST, "--ros-args", "-p", "output_width:=32", "-p", "output_height:=32",
                            "-p", "max_age_s:=0.4"])
    assert spin_until(ros_node, lambda: len(observations) >= 3, 30), proc.stderr.read() if proc.poll() else ""
    return drivers, observations, diagnostics


def ingest_status(diagnostics, name: str):
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name == name:
                return status
    return None


def test_observations_carry_both_cameras_resized_with_metric_depth(graph):
    _, observations, _ = graph
    obs = observations[-1]
    assert [c.name for c in obs.cameras] == ["scene", "wrist"]
    for frame in obs.cameras:
        assert (frame.rgb.encoding, frame.rgb.width, frame.rgb.height, frame.rgb.step) == ("rgb8", 32, 32, 96)
        assert (frame.depth.encoding, frame.depth.width, frame.depth.height) == ("32FC1", 32, 32)
        assert (frame.info.width, frame.info.height) == (32, 32)
        assert frame.info.k[0] == pytest.approx(50.0 * 32 / 48)
        assert frame.rgb.header.frame_id == f"{frame.name}_camera_optical_frame"
        rgb = np.frombuffer(bytes(frame.rgb.data), np.uint8).reshape(32, 32, 3)
        assert rgb[16, 16].tolist() == [10, 20, 30]  # wrist's bgr8 came out as the same RGB
    scene_depth = np.frombuffer(bytes(obs.cameras[0].depth.data), "<f4")
    wrist_depth = np.frombuffer(bytes(obs.cameras[1].depth.data), "<f4")
    np.testing.assert_allclose(scene_depth, 1.5)  # 1500 mm
    np.testing.assert_allclose(wrist_depth, 0.8, rtol=1e-6)


def test_observation_stamp_is_the_camera_stamp_and_skew_at_most_one_state_tick(graph):
    drivers, observations, _ = graph
    obs = observations[-1]
    assert stamp_of(obs) in drivers.state_stamps  # the drivers stamp frames with a joint-state tick
    assert all(stamp_of(c.rgb) == stamp_of(obs) for c in obs.cameras)
    assert stamp_of(obs.joint_state) in drivers.state_stamps
    assert obs.sync_skew_s == pytest.approx(abs(stamp_of(obs.joint_state) - stamp_of(obs)))
    assert obs.sync_skew_s <= 0.005 + 1e-6  # that tick's state, or the one before if it was read later
    assert obs.header.frame_id == "base_link" and obs.ee_pose.header.frame_id == "base_link"
    assert 0.05 < obs.ee_pose.pose.position.z < 1.0 and list(obs.joint_state.name) == list(DRIVER_JOINT_NAMES)
    stamps = [stamp_of(o) for o in observations]
    assert stamps == sorted(set(stamps))  # every observation new: no frame used twice


def test_a_stopped_camera_stops_observations_with_a_diagnostic_naming_it_and_they_resume(graph, ros_node):
    drivers, observations, diagnostics = graph
    drivers.running["wrist"] = False
    spin_until(ros_node, lambda: False, 0.5)
    stopped_at = len(observations)

    def reported():
        status = ingest_status(diagnostics, "camera_ingest: observations")
        return status is not None and status.level == b"\x02" and "wrist: newest rgb is" in status.message

    assert spin_until(ros_node, reported, 5), [s.message for s in diagnostics[-1].status]
    assert len(observations) == stopped_at  # nothing while the wrist is away
    camera = ingest_status(diagnostics, "camera_ingest: camera wrist")
    assert camera.level == b"\x02" and camera.message.startswith("wrist: newest")
    drivers.running["wrist"] = True
    assert spin_until(ros_node, lambda: len(observations) >= stopped_at + 3, 10)
    assert spin_until(ros_node, lambda: ingest_status(diagnostics, "camera_ingest: observations").level == b"\x00", 5)


def test_instruction_from_the_topic_and_the_service_reach_the_observations(graph, ros_node):
    _, observations, _ = graph
    pub = ros_node.create_publisher(String, STACK.instruction, 10)
    assert spin_until(ros_node, lambda: pub.get_subscription_count() > 0, 10)
    pub.publish(String(data="pick up the pink ball"))
    assert spin_until(ros_node, lambda: observations[-1].instruction == "pick up the pink ball", 5)
    client = ros_node.create_client(SetInstruction, STACK.set_instruction_service)
    assert spin_until(ros_node, client.service_is_ready, 10)
    future = client.call_async(SetInstruction.Request(instruction="put it in the box"))
    assert spin_until(ros_node, future.done, 5) and future.result().success
    assert spin_until(ros_node, lambda: observations[-1].instruction == "put it in the box", 5)


def test_bad_parameters_exit_with_code_2_and_say_why(processes):
    proc = processes.start([INGEST, "--ros-args", "-p", "source:=usb"])
    assert proc.wait(30) == 2
    assert "parameter source must be one of 'topics', 'opencv'" in proc.stderr.read()


def test_with_the_lockstep_sim_bridge_each_frame_set_gets_an_observation_at_its_sim_time(processes, ros_node):
    from ssm_vla_msgs.msg import ActionChunk

    from bridge_helpers import start_bridge

    start_bridge(processes, "ingest_bridge", timing_mode="lockstep", lockstep_wait_for="action_chunk")
    processes.start([INGEST, "--ros-args", "-p", "use_sim_time:=true", "-p", "output_width:=0",
                     "-p", "output_height:=0"])
    chunks = ros_node.create_publisher(ActionChunk, STACK.action_chunk, 10)
    observations: list[Observation] = []

    def answer(obs: Observation) -> None:  # be the policy the bridge waits for
        observations.append(obs)
        chunk = ActionChunk(action_space="joint_absolute@1", horizon=0, action_dim=7)
        chunk.header.stamp = obs.header.stamp
        chunks.publish(chunk)

    ros_node.create_subscription(Observation, STACK.observation, answer, 10)
    assert spin_until(ros_node, lambda: len({stamp_of(o) for o in observations}) >= 5, 60)
    # One Observation per 10 Hz frame, none skipped. A set the bridge re-sent (it does while it waits,
    # for an answer that was lost) may be answered twice, with the same stamp.
    stamps = sorted({stamp_of(o) for o in observations})
    assert all(abs(b - a - 0.1) < 1e-6 for a, b in itertools.pairwise(stamps))
    obs = observations[-1]
    assert obs.sync_skew_s <= 0.005 + 1e-6
    assert [(c.rgb.encoding, c.rgb.width, c.depth.encoding, c.depth.height) for c in obs.cameras] == [
        ("rgb8", 128, "32FC1", 128)] * 2
