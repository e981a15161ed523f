"""A spin that SIGINT/SIGTERM ends is a clean exit; an error of a live context is not swallowed (no ROS graph)."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from ssm_vla_ros.node_runtime import until_shutdown


@pytest.fixture
def spinning():
    """(context, executor) with a node on it, as a node's process has them before a signal arrives."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("until_shutdown_under_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield context, executor
    node.destroy_node()
    context.try_shutdown()


def test_a_spin_whose_context_was_shut_down_under_it_ends_quietly(spinning):
    # What rclpy's signal handler does between the loop's rclpy.ok() and the next wait set: the spin then raises
    # RCLError ("the given context is not valid"), which a benchmark's subscriber reported as a failure.
    context, executor = spinning
    context.shutdown()
    with until_shutdown(context):
        executor.spin_once(timeout_sec=0.1)


def test_a_runtime_error_while_the_context_is_up_goes_on_up(spinning):
    context, _ = spinning
    with pytest.raises(RuntimeError, match="a real failure"), until_shutdown(context):
        raise RuntimeError("a real failure")


def test_ctrl_c_ends_the_spin_quietly(spinning):
    context, _ = spinning
    with until_shutdown(context):
        raise KeyboardInterrupt
