"""The executor in a lock-step sim, against a hand-driven joint state stream (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from ssm_vla.interface import DRIVER_JOINT_NAMES
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla_msgs.msg import ActionChunk
from ssm_vla_policy.ament import find_executable
from ssm_vla_ros.chunk_messages import chunk_message
from std_msgs.msg import Header

pytestmark = pytest.mark.ros
EXECUTOR = find_executable("ssm_vla_policy", "executor")
HOME = [*HOME_ARM_POSITIONS, 0.03]


def _stamp(tick: int) -> Time:
    ns = 100_000_000_000 + tick * 5_000_000  # 100 s into a sim run, 5 ms ticks
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Driver:
    """Plays the sim: a joint state per tick; the arm goes wherever the last command said."""

    def __init__(self, node):
        self.node, self.arm, self.commands, self.receipts = node, list(HOME), [], []
        self.states = node.create_publisher(JointState, "joint_states_single", 10)
        self.clock = node.create_publisher(Clock, "/clock", 10)
        self.chunks = node.create_publisher(ActionChunk, "action_chunk", 10)
        node.create_subscription(JointState, "joint_ctrl_single", self.commands.append, 50)
        node.create_subscription(Header, "chunk_receipts", self.receipts.append, 10)

    def tick(self, tick: int) -> JointState:
        """Publish the state of `tick` and wait for the executor's command stamped with it."""
        state = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in self.arm])
        state.header.stamp = _stamp(tick)
        count = len(self.commands)
        self.clock.publish(Clock(clock=state.header.stamp))
        self.states.publish(state)
        assert spin_until(self.node, lambda: len(self.commands) > count, 10), f"no command for tick {tick}"
        command = self.commands[-1]
        assert command.header.stamp == state.header.stamp
        self.arm = list(command.position)
        return command


@pytest.fixture
def driver(processes, ros_node):
    processes.start([EXECUTOR, "--ros-args", "-p", "cycle_trigger:=joint_state", "-p", "lockstep_chunk_delay_s:=0.01",
                     "-p", "use_sim_time:=true"])
    drv = Driver(ros_node)
    assert spin_until(ros_node, lambda: drv.states.get_subscription_count() > 0 and
                      drv.chunks.get_subscription_count() > 0, 30)
    return drv


def test_a_re_sent_tick_is_answered_with_the_same_command_not_a_second_step(driver):
    for tick in range(5):
        driver.tick(tick)
    rows = np.tile(np.array(HOME), (10, 1))
    rows[:, 0] += np.linspace(0.03, 0.3, 10)
    driver.chunks.publish(chunk_message(rows, "joint_absolute@1", 0.1, _stamp(4)))
    assert spin_until(driver.node, lambda: bool(driver.receipts), 10), "no receipt for the chunk"
    assert driver.receipts[-1].stamp == _stamp(4)
    for tick in range(5, 30):  # moving now
        driver.tick(tick)
    first = driver.tick(30)
    driver.arm = list(first.position)
    again = driver.tick(30)  # the sim waited and sent tick 30 once more
    later = driver.tick(31)
    assert list(again.position) == list(first.position)
    assert first.position[0] > 1e-3  # under way
    assert later.position[0] > first.position[0] + 1e-6  # and the motion goes on from there
