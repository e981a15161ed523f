"""A spin or a start-up that SIGINT/SIGTERM ends is a clean exit; an error of a live context is not swallowed (no ROS
graph)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from ssm_vla_ros.node_runtime import RCLError, shut_down, until_shutdown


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


def test_a_context_the_signal_handler_shut_down_under_try_shutdown_is_no_error(spinning, monkeypatch):
    # rclpy's signal thread shuts the context down between try_shutdown's ok() and its call (finding 20)
    context, _ = spinning

    def racing_try_shutdown(context=None):
        context.shutdown()
        raise RCLError("failed to shutdown: rcl_shutdown already called on the given context")

    monkeypatch.setattr(rclpy, "try_shutdown", racing_try_shutdown)
    shut_down(context)
    assert not rclpy.ok(context=context)


def test_a_failing_shutdown_of_a_live_context_goes_on_up(spinning, monkeypatch):
    context, _ = spinning

    def failing_try_shutdown(context=None):
        raise RCLError("a real failure")

    monkeypatch.setattr(rclpy, "try_shutdown", failing_try_shutdown)
    with pytest.raises(RuntimeError, match="a real failure"):
        shut_down(context)


SIGNALLED_IMPORT = """
import signal, threading
signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)  # a Ctrl-C in the middle of an import
total = sum(range(100000))  # bytecode after the signal: where Python would raise KeyboardInterrupt
finished = True
"""


def preload_in_a_child(tmp_path, module: str, sigint: str) -> list[str]:
    """What `preload([module])` returns, and whether the module finished, in a process whose SIGINT starts as
    `sigint` (a terminal's default, or a background job's SIG_IGN, which a test run from one would pass on)."""
    probe = (f"import signal, sys; signal.signal(signal.SIGINT, {sigint}); "
             f"from ssm_vla_ros.node_runtime import preload; ok = preload([{module!r}]); "
             f"print(ok, sys.modules[{module!r}].finished)")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_a_sigint_during_the_heavy_imports_waits_until_they_are_done_and_then_ends_the_node(tmp_path):
    (tmp_path / "signalled_import.py").write_text(SIGNALLED_IMPORT)
    assert preload_in_a_child(tmp_path, "signalled_import", "signal.default_int_handler") == ["False", "True"]


def test_an_ignored_sigint_stays_ignored_during_the_heavy_imports(tmp_path):
    (tmp_path / "signalled_import.py").write_text(SIGNALLED_IMPORT)
    assert preload_in_a_child(tmp_path, "signalled_import", "signal.SIG_IGN") == ["True", "True"]


def test_heavy_imports_without_a_signal_are_imported(tmp_path):
    (tmp_path / "quiet_import.py").write_text("finished = True\n")
    assert preload_in_a_child(tmp_path, "quiet_import", "signal.default_int_handler") == ["True", "True"]
