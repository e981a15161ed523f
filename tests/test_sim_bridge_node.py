"""The sim bridge behind the Piper driver's interface, exercised over ROS from another process."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from bridge_helpers import BRIDGE, Watch, stamp_of, start_bridge
from ros_helpers import spin_until, wait_for_node
from ssm_vla.interface import DRIVER_JOINT_NAMES

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def realtime(module_processes, module_ros_node):
    proc = start_bridge(module_processes, "bridge_under_test", timing_mode="realtime")
    watch = Watch(module_ros_node)
    assert wait_for_node(module_ros_node, "bridge_under_test", 40), proc.poll()
    assert spin_until(module_ros_node, lambda: len(watch.states) > 20 and all(watch.images.values()), 30)
    return watch


def test_joint_states_are_the_drivers_seven_entries_with_the_gripper_in_metres(realtime):
    state = realtime.states[-1]
    assert list(state.name) == list(DRIVER_JOINT_NAMES)
    assert len(state.position) == 7 and len(state.velocity) == 6 and len(state.effort) == 7  # the 7th: gripper
    assert 0.0 <= state.position[6] <= 0.07


def test_joint_states_and_clock_tick_at_200_hz_of_sim_time(realtime):
    realtime.spin(1.0)
    stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in realtime.states[-100:]]
    assert np.allclose(np.diff(stamps), 0.005, atol=1e-6)
    assert np.allclose(np.diff(realtime.clocks[-100:]), 0.005, atol=1e-6)


def test_camera_frames_come_at_10_hz_of_sim_time_with_their_optical_frame(realtime):
    for topic, frames in realtime.images.items():
        stamps = [f.header.stamp.sec + f.header.stamp.nanosec * 1e-9 for f in frames[-5:]]
        assert np.allclose(np.diff(stamps), 0.1, atol=1e-6), topic
        camera = topic.split("/")[1]
        assert frames[-1].header.frame_id == f"{camera}_camera_optical_frame"


def test_colour_is_rgb8_and_depth_is_metric_32fc1(realtime):
    rgb = realtime.images["cameras/scene/color/image_raw"][-1]
    depth = realtime.images["cameras/scene/depth/image_raw"][-1]
    assert (rgb.encoding, rgb.width, rgb.height, rgb.step) == ("rgb8", 128, 128, 384)
    assert (depth.encoding, depth.step) == ("32FC1", 512)
    metres = np.frombuffer(bytes(depth.data), dtype="<f4")
    assert 0.3 < np.median(metres[metres > 0]) < 1.5  # the table, seen from about 0.8 m


def test_camera_info_carries_the_pinhole_intrinsics(realtime):
    info = realtime.infos[-1]
    fy = 128 / (2 * math.tan(math.radians(45.0) / 2))
    assert info.k[0] == pytest.approx(fy) and info.k[4] == pytest.approx(fy)
    assert info.k[2] == pytest.approx(64.0) and info.k[5] == pytest.approx(63.0)
    assert info.header.frame_id == "scene_camera_optical_frame"


def test_commands_are_ignored_until_the_arm_is_enabled(realtime):
    before = realtime.position()
    target = list(before)
    target[0] = before[0] + 0.3
    realtime.command(target)
    realtime.spin(1.0)
    assert realtime.position()[0] == pytest.approx(before[0], abs=1e-3)


def test_an_enabled_arm_follows_a_command_and_holds_when_commands_stop(realtime):
    realtime.enable_at_home()
    target = list(realtime.position())
    target[0] = 0.25
    target[6] = 0.03
    realtime.command(target)
    realtime.spin(2.0)
    assert realtime.position()[0] == pytest.approx(0.25, abs=0.01)
    assert realtime.position()[6] == pytest.approx(0.03, abs=0.002)
    held = realtime.position()
    realtime.spin(1.0)
    assert np.allclose(realtime.position(), held, atol=2e-3)


def test_enabling_closes_the_gripper_as_the_driver_does(realtime):
    realtime.reset(["put_ball_in_box"], 0, "A")  # episodes start with the gripper open
    realtime.spin(0.3)
    assert realtime.position()[6] > 0.04
    realtime.enable()
    realtime.spin(1.0)
    assert realtime.position()[6] < 0.005


def test_a_disabled_arm_is_limp_as_the_real_one_is(realtime):
    realtime.enable_at_home()
    held = realtime.position()
    realtime.enable(False)
    realtime.spin(1.0)
    sag = np.abs(np.array(realtime.position()[:6]) - np.array(held[:6])).max()
    assert sag > 0.05, f"the arm held within {sag:.3f} rad with its motors off"


@pytest.mark.parametrize("names, change", [
    (DRIVER_JOINT_NAMES[1:], None),  # joint1 missing: the real driver would drive it to 0 rad
    (("joint9",) + DRIVER_JOINT_NAMES[1:], None),
    (DRIVER_JOINT_NAMES, (0, math.nan)),
    (DRIVER_JOINT_NAMES, (0, 2.9)),  # beyond joint1's 2.618 rad limit
    (DRIVER_JOINT_NAMES, (6, 0.2)),  # gripper beyond 0.07 m
])
def test_a_bad_command_is_not_applied_and_the_arm_holds(realtime, names, change):
    realtime.enable_at_home()
    held = realtime.position()
    positions = [held[DRIVER_JOINT_NAMES.index(n)] if n in DRIVER_JOINT_NAMES else 0.0 for n in names]
    positions = [p - 0.2 if i == 1 else p for i, p in enumerate(positions)]  # would visibly move joint2
    if change is not None:
        positions[change[0]] = change[1]
    realtime.command(positions, names)
    realtime.spin(1.0)
    assert np.allclose(realtime.position(), held, atol=2e-3)


def test_reset_starts_the_requested_episode_and_reports_it(realtime):
    response = realtime.reset(["open_drawer", "put_block_in_drawer"], 7, "B")
    assert response.success, response.message
    status = response.status
    assert list(status.tasks) == ["open_drawer", "put_block_in_drawer"]
    assert (status.seed, status.variant, status.current_subtask, status.success) == (7, "B", 0, False)
    assert list(status.subtask_done) == [False, False] and status.instruction
    realtime.spin(0.5)
    assert realtime.episodes[-1].episode_id == status.episode_id


def test_the_same_reset_gives_the_same_start_bit_for_bit(realtime):
    def states_by_tick(response) -> dict[int, JointState]:
        """The states of the first 0.5 s after the reset, keyed by tick since its start. A busy test
        process may miss some of them (200 Hz into a depth-50 queue: a 0.25 s stall loses states); the ticks
        both runs saw compare."""
        start = response.status.header.stamp.sec + response.status.header.stamp.nanosec * 1e-9
        # only the newest states are looked at: scanning the module's whole history on every spin slows the
        # test process until it drops states
        assert spin_until(realtime.node, lambda: bool(realtime.states) and stamp_of(realtime.states[-1]) >= start + 0.5,
                          10)
        recent = []
        for state in reversed(realtime.states):
            if stamp_of(state) < start:
                break
            recent.append(state)
        return {round((stamp_of(s) - start) / 0.005): s for s in recent if stamp_of(s) <= start + 0.5}

    runs = []
    for _ in range(2):
        response = realtime.reset(["stack_blocks"], 3, "C")
        assert response.success
        runs.append(states_by_tick(response))
    first, second = runs
    assert first and second, f"no state of the first 0.5 s after a reset arrived ({len(first)}, {len(second)})"
    assert min(stamp_of(s) for s in second.values()) > max(stamp_of(s) for s in first.values())  # time goes on
    common = sorted(set(first) & set(second))
    assert len(common) >= 10, f"only ticks {common} arrived in both runs ({sorted(first)}, {sorted(second)})"
    for tick in common:
        a, b = first[tick], second[tick]
        assert list(a.position) == list(b.position) and list(a.velocity) == list(b.velocity), f"tick {tick}"


def test_a_reset_that_cannot_be_done_is_refused_with_the_reason(realtime):
    response = realtime.reset(["close_drawer", "close_drawer"], 0, "A")
    assert not response.success and "close_drawer" in response.message
    assert not realtime.reset(["fly_away"], 0, "A").success
    assert "unknown scene variant 'Z'" in realtime.reset(["open_drawer"], 0, "Z").message


def test_a_reset_during_motion_is_clean(realtime):
    realtime.enable_at_home()
    target = list(realtime.position())
    target[0] = -0.4
    realtime.command(target)
    realtime.spin(0.1)
    assert realtime.reset(["lift_blue_block"], 1, "A").success
    realtime.spin(1.0)
    assert abs(realtime.position()[0]) < 0.02  # back at home, not still heading for -0.4


def test_a_command_stamped_before_a_reset_is_not_applied_to_the_new_episode(realtime):
    realtime.enable_at_home()
    reset = realtime.reset(["lift_blue_block"], 1, "A")
    start = list(realtime.position())
    late = JointState(name=list(DRIVER_JOINT_NAMES), position=[start[0] + 0.3, *start[1:]])
    late.header.stamp = reset.status.header.stamp
    late.header.stamp.sec -= 1  # sent for the arm before the reset teleported it
    realtime.command_pub.publish(late)
    realtime.spin(1.0)
    assert realtime.position()[0] == pytest.approx(start[0], abs=2e-3)
    fresh = JointState(name=list(DRIVER_JOINT_NAMES), position=[start[0] + 0.3, *start[1:]])
    fresh.header.stamp = realtime.states[-1].header.stamp
    realtime.command_pub.publish(fresh)
    realtime.spin(1.0)
    assert realtime.position()[0] == pytest.approx(start[0] + 0.3, abs=0.01)


def test_the_driver_s_other_topics_are_published_as_the_driver_does(realtime):
    from piper_msgs.msg import PiperStatusMsg

    got: dict[str, list] = {"joint_states_feedback": [], "joint_ctrl": [], "arm_status": []}
    node = realtime.node
    for topic, kind in (("joint_states_feedback", JointState), ("joint_ctrl", JointState),
                        ("arm_status", PiperStatusMsg)):
        node.create_subscription(kind, topic, got[topic].append, 50)
    assert spin_until(node, lambda: all(len(v) > 10 for v in got.values()), 20), {k: len(v) for k, v in got.items()}
    feedback, ctrl, status = got["joint_states_feedback"][-1], got["joint_ctrl"][-1], got["arm_status"][-1]
    assert list(feedback.name) == list(DRIVER_JOINT_NAMES) and len(feedback.effort) == 7
    assert list(ctrl.name) == list(DRIVER_JOINT_NAMES) and len(ctrl.position) == 7
    assert status.arm_status == 0 and status.err_code == 0
    assert not any(getattr(status, f"communication_status_joint_{i}") for i in range(1, 7))


def test_an_injected_joint_state_drop_stops_the_states_until_cleared_and_a_bad_one_is_refused(realtime):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    arrivals: list[float] = []
    node = realtime.node
    node.create_subscription(JointState, "joint_states_single", lambda _: arrivals.append(time.monotonic()), 50)
    client = node.create_client(SetParameters, "/bridge_under_test/set_parameters")
    assert spin_until(node, lambda: client.service_is_ready() and len(arrivals) > 10, 20)

    def set_fault(value):
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter("fault_joint_states", value=value).to_parameter_msg()]))
        assert spin_until(node, future.done, 10)
        return future.result().results[0]

    assert set_fault("drop").successful
    spin_until(node, lambda: False, 0.2)  # states already on their way
    during = len(arrivals)
    spin_until(node, lambda: False, 0.5)
    assert len(arrivals) == during
    refused = set_fault("stall")
    assert not refused.successful and "drop" in refused.reason
    assert set_fault("").successful
    assert spin_until(node, lambda: len(arrivals) > during + 10, 10)


def test_an_injected_firmware_fault_shows_on_arm_status_and_clears(realtime):
    from piper_msgs.msg import PiperStatusMsg
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    statuses: list = []
    node = realtime.node
    node.create_subscription(PiperStatusMsg, "arm_status", statuses.append, 50)
    client = node.create_client(SetParameters, "/bridge_under_test/set_parameters")
    assert spin_until(node, client.service_is_ready, 20)

    def set_faults(**values):
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]))
        assert spin_until(node, future.done, 10)
        return future.result().results

    assert all(r.successful for r in set_faults(fault_arm_status=0x05, fault_communication_joints="4"))
    # rclpy applies the parameters of one request one at a time: wait for the status that shows both.
    assert spin_until(node, lambda: statuses and statuses[-1].arm_status == 0x05 and
                      statuses[-1].communication_status_joint_4, 10)
    assert not statuses[-1].communication_status_joint_3
    refused = set_faults(fault_angle_limit_joints="9")
    assert not refused[0].successful and "fault_angle_limit_joints" in refused[0].reason
    assert all(r.successful for r in set_faults(fault_arm_status=0, fault_communication_joints=""))
    assert spin_until(node, lambda: statuses[-1].arm_status == 0 and not statuses[-1].communication_status_joint_4, 10)


def _sim_statuses(node, count: int, topic: str = "sim_status", timeout_s: float = 15.0) -> list:
    from ssm_vla_msgs.msg import SimStatus

    got: list[SimStatus] = []
    node.create_subscription(SimStatus, topic, got.append, 10)
    assert spin_until(node, lambda: len(got) >= count, timeout_s), f"{len(got)} SimStatus messages on {topic}"
    return got


def test_the_bridge_reports_its_real_time_factor_on_a_typed_topic(realtime):
    from ssm_vla_msgs.msg import SimStatus

    statuses = _sim_statuses(realtime.node, 3)
    last = statuses[-1]
    assert last.timing_mode == "realtime" and last.expert_state == SimStatus.EXPERT_OFF
    assert 0.2 < last.real_time_factor < 2.0  # stepping on the wall clock, whatever the machine's load
    assert statuses[-1].sim_time_s > statuses[0].sim_time_s


def test_the_scripted_expert_s_state_is_on_the_typed_status_for_its_episode(processes, ros_node):
    from ssm_vla_msgs.msg import EpisodeStatus, SimStatus

    # in a namespace of its own: the module's bridge publishes on the same topics
    processes.start([BRIDGE, "--ros-args", "-r", "__node:=bridge_with_expert", "-r", "__ns:=/with_expert",
                     "-p", "timing_mode:=realtime", "-p", "expert_policy:=true"])
    episodes: list[EpisodeStatus] = []
    ros_node.create_subscription(EpisodeStatus, "/with_expert/episode_status", episodes.append, 10)
    assert spin_until(ros_node, lambda: episodes, 60)
    status = _sim_statuses(ros_node, 1, "/with_expert/sim_status")[-1]
    assert status.expert_state == SimStatus.EXPERT_RUNNING, status
    assert status.expert_episode_id == episodes[-1].episode_id
    # no camera ingest here: no observation has come, so no chunk, and no subtask begun
    assert (status.expert_subtask, status.expert_chunks, status.expert_message) == (0, 0, "")
