"""The robot_state executable: the robot model on the graph, as RViz and Foxglove read it."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_helpers import spin_until, wait_for_node
from sensor_msgs.msg import JointState
from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK
from ssm_vla.robot.description import CAMERA_OPTICAL_FRAMES, load_description
from ssm_vla.robot.transforms import RobotTransforms
from ssm_vla_ros import qos
from ssm_vla_policy.ament import find_executable
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

pytestmark = pytest.mark.ros
ARM = np.array([0.1, 1.2, -0.9, 0.2, 0.8, 0.3])
OPENING = 0.03


def state(i: int, positions=None) -> JointState:
    msg = JointState(name=list(DRIVER_JOINT_NAMES), position=list(positions if positions is not None else
                                                                   [*ARM, OPENING]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100, i * 5_000_000  # the driver's 200 Hz
    return msg


@pytest.fixture
def robot_state(processes, ros_node):
    received = {"description": [], "static": [], "tf": [], "diagnostics": []}
    ros_node.create_subscription(String, STACK.robot_description, received["description"].append, qos.LATCHED)
    ros_node.create_subscription(TFMessage, STACK.tf_static, received["static"].append, qos.TF_STATIC)
    ros_node.create_subscription(TFMessage, STACK.tf, received["tf"].append, qos.TF)
    ros_node.create_subscription(DiagnosticArray, STACK.diagnostics, received["diagnostics"].append, qos.STATUS)
    states = ros_node.create_publisher(JointState, DRIVER.joint_states, qos.DRIVER_FEEDBACK)
    proc = processes.start([find_executable("ssm_vla_policy", "robot_state"), "--ros-args",
                            "-p", "publish_rate_hz:=50.0"])
    assert wait_for_node(ros_node, "robot_state"), proc.communicate(timeout=5)
    assert spin_until(ros_node, states.get_subscription_count, 20), "robot_state never subscribed"
    yield ros_node, states, received, proc


def test_the_urdf_and_the_static_frames_reach_a_late_listener(robot_state):
    ros_node, _, received, _ = robot_state
    assert spin_until(ros_node, lambda: received["description"] and received["static"], 10)
    assert received["description"][0].data == load_description().urdf
    children = {t.child_frame_id for t in received["static"][0].transforms}
    assert set(CAMERA_OPTICAL_FRAMES.values()) | {"tcp"} <= children


def test_joint_transforms_follow_the_joint_states_stamped_as_measured(robot_state):
    ros_node, states, received, _ = robot_state
    for i in range(100):  # 0.5 s of the driver's 200 Hz states, paced as the driver sends them
        states.publish(state(i))
        time.sleep(0.005)
    assert spin_until(ros_node, lambda: any(m.transforms[0].header.stamp.nanosec >= 400_000_000
                                            for m in received["tf"]), 10)
    spin_until(ros_node, lambda: False, 0.3)  # the rest of them
    expected = {t.child: t for t in RobotTransforms().joint_transforms(ARM, OPENING)}
    message = received["tf"][0]
    assert message.transforms[0].header.stamp.sec == 100
    assert {t.child_frame_id for t in message.transforms} == set(expected)
    for t in message.transforms:
        want = expected[t.child_frame_id]
        assert t.header.frame_id == want.parent
        got = t.transform
        np.testing.assert_allclose([got.translation.x, got.translation.y, got.translation.z], want.translation)
        np.testing.assert_allclose([got.rotation.x, got.rotation.y, got.rotation.z, got.rotation.w],
                                   want.rotation_xyzw)
    # At most 50 Hz of the 200 Hz states: one in four stamps (25 for all 100).
    assert 20 <= len(received["tf"]) <= 25


def test_a_state_with_nan_gives_no_transforms_and_a_warning(robot_state):
    ros_node, states, received, proc = robot_state
    states.publish(state(0, [*ARM[:5], float("nan"), OPENING]))
    states.publish(state(10))

    def warned():
        return any(s.name == "robot_state: tf" and "NaN" in s.message for a in received["diagnostics"]
                   for s in a.status)

    assert spin_until(ros_node, lambda: received["tf"] and warned(), 10)
    assert [m.transforms[0].header.stamp.nanosec for m in received["tf"]] == [50_000_000]
    assert proc.poll() is None
