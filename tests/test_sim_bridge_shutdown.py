"""A signal while the sim bridge starts its first episode ends the process at once, not after the reset timeout."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.ros

# In its own process: the bridge is built on rclpy's global context, which the signal (here: rclpy.shutdown from
# another thread, which is what rclpy's SIGINT handler does) shuts down. The first reset stands for one that was
# still building the scene then: it ends on a publish refused by the dead context, as a real one does.
SCRIPT = textwrap.dedent("""
    import json, threading, time
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy._rclpy_pybind11 import RCLError
    from piper_sim_bridge import sim_bridge_node

    def reset_until_the_signal(self, *args, **kwargs):
        while self.context.ok():
            time.sleep(0.01)
        raise RCLError("publisher's context is invalid")

    sim_bridge_node.SimBridgeNode._reset = reset_until_the_signal
    rclpy.init()
    threading.Timer(1.0, rclpy.shutdown).start()
    started = time.monotonic()
    try:
        sim_bridge_node.SimBridgeNode()
        outcome = "constructed"
    except ExternalShutdownException:
        outcome = "ExternalShutdownException"
    except Exception as exc:
        outcome = f"{type(exc).__name__}: {exc}"
    print(json.dumps({"outcome": outcome, "seconds": time.monotonic() - started}))
""")


def test_a_signal_during_the_first_reset_ends_the_construction_as_a_shutdown():
    # conftest has set this process's own ROS domain, localhost discovery and log directory: the child inherits them
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["outcome"] == "ExternalShutdownException"  # run_node takes it as a clean end: exit 0
    assert report["seconds"] < 10  # the reset timeout is 30 s
