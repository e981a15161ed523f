"""Sim data to ROS messages and back (no ROS graph needed)."""

import numpy as np
import pinocchio as pin
import pytest
from builtin_interfaces.msg import Time

from piper_sim_bridge.ros_conversions import pose_message
from piper_sim_bridge.world import pose_from_pybullet
from ssm_vla_ros.node_runtime import to_seconds, to_time


def test_a_pose_message_carries_the_same_transform():
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(0.3, -1.2, 2.9)
    T[:3, 3] = [0.25, -0.1, 0.12]
    msg = pose_message(T)
    q = (msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w)
    assert pose_from_pybullet([msg.position.x, msg.position.y, msg.position.z], q) == pytest.approx(T, abs=1e-12)


@pytest.mark.parametrize("seconds", [0.0, 0.005, 12.345, 1797212077.252695])
def test_times_round_trip_to_the_nanosecond(seconds):
    t = to_time(seconds)
    assert 0 <= t.nanosec < 1_000_000_000
    assert to_seconds(t) == pytest.approx(seconds, abs=1e-9 * max(1.0, seconds / 1e6))


def test_a_wall_clock_stamp_survives_float_seconds_and_back_exactly():
    # Nodes carry stamps as float seconds; an Observation stamped with its camera's time must carry
    # the very stamp the camera sent, or nobody can match the two by equality.
    rng = np.random.default_rng(0)
    for sec, nanosec in zip(rng.integers(1_700_000_000, 1_900_000_000, 2000), rng.integers(0, 1_000_000_000, 2000)):
        seconds = to_seconds(Time(sec=int(sec), nanosec=int(nanosec)))
        assert to_seconds(to_time(seconds)) == seconds
