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
    """Plays the sim: a joint state and the held target (joint_ctrl) per tick; the arm goes wherever the last
    command said."""

    def __init__(self, node):
        self.node, self.arm, self.commands, self.receipts = node, list(HOME), [], []
        self.held = list(HOME)  # the target the driver holds: the last command, HOME before the first
        self.states = node.create_publisher(JointState, "joint_states_single", 10)
        self.held_targets = node.create_publisher(JointState, "joint_ctrl", 10)
        self.clock = node.create_publisher(Clock, "/clock", 10)
        self.chunks = node.create_publisher(ActionChunk, "action_chunk", 10)
        node.create_subscription(JointState, "joint_ctrl_single", self.commands.append, 50)
        node.create_subscription(Header, "chunk_receipts", self.receipts.append, 10)

    def tick(self, tick: int, held_from_send: int = 0) -> JointState:
        """Publish the state of `tick` and wait for the executor's command stamped with it; the held target goes
        with each send from `held_from_send` on."""
        state = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in self.arm])
        state.header.stamp = _stamp(tick)
        count = len(self.commands)
        held = JointState(name=list(DRIVER_JOINT_NAMES), position=[float(v) for v in self.held])
        held.header.stamp = state.header.stamp
        for send in range(50):  # as the sim does: the tick again every 0.2 s until it is answered
            self.clock.publish(Clock(clock=state.header.stamp))
            self.states.publish(state)
            if send >= held_from_send:
                self.held_targets.publish(held)  # after the state: the executor may hear it second
            if spin_until(self.node, lambda: len(self.commands) > count, 0.2):
                break
        assert len(self.commands) > count, f"no command for tick {tick}"
        command = self.commands[-1]
        assert command.header.stamp == state.header.stamp
        self.arm = self.held = list(command.position)
        return command


@pytest.fixture
def driver(processes, ros_node):
    processes.start([EXECUTOR, "--ros-args", "-p", "cycle_trigger:=joint_state", "-p", "lockstep_chunk_delay_s:=0.01",
                     "-p", "use_sim_time:=true"])
    drv = Driver(ros_node)
    assert spin_until(ros_node, lambda: drv.states.get_subscription_count() > 0 and
                      drv.held_targets.get_subscription_count() > 0 and drv.chunks.get_subscription_count() > 0, 30)
    return drv


def test_a_new_executor_answers_its_first_tick_from_the_target_the_driver_holds_even_when_it_comes_late(driver):
    # restarted with the gripper closed on a 2 cm object: the driver holds "closed", the gripper measures 2 cm
    driver.held = [*HOME[:6], 0.0]
    driver.arm = [*HOME[:6], 0.02]
    first = driver.tick(0, held_from_send=1)  # the first send of tick 0 finds it waiting for the target
    assert list(first.position)[:6] == pytest.approx(HOME[:6], abs=1e-9)
    assert first.position[6] == 0.0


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
