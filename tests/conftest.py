"""Isolation for every test process.

Each pytest process claims a ROS_DOMAIN_ID no other process on this machine holds (an flock per
id), restricts discovery to localhost and logs into a temporary ROS_LOG_DIR, before anything
imports rclpy. Child processes inherit all three. Every process a test starts is ended.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from ssm_vla_policy.domains import claim_domain_id

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.prefix) / "bin"

_LOG_DIR = tempfile.mkdtemp(prefix="ssm-vla-test-ros-log-")
os.environ["ROS_DOMAIN_ID"] = str(claim_domain_id())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_LOG_DIR"] = _LOG_DIR
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ["PYTHONUNBUFFERED"] = "1"


def pytest_unconfigure(config):
    shutil.rmtree(_LOG_DIR, ignore_errors=True)


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} discovery=LOCALHOST ROS_LOG_DIR={_LOG_DIR}"


class ProcessPool:
    """Starts processes for one test and guarantees they are gone afterwards."""

    def __init__(self) -> None:
        self._procs: list[subprocess.Popen] = []
        self._logs: list = []

    def start(self, argv, log: Path | None = None, **kwargs) -> subprocess.Popen:
        """`log`: a file for the process's stdout and stderr (read it any time), instead of pipes."""
        if log is not None:
            self._logs.append(open(log, "w"))  # noqa: SIM115 (closed in end_all, after the process)
            kwargs.update(stdout=self._logs[-1], stderr=subprocess.STDOUT)
        kwargs.setdefault("stdout", subprocess.PIPE)
        kwargs.setdefault("stderr", subprocess.PIPE)
        kwargs.setdefault("text", True)
        proc = subprocess.Popen([str(a) for a in argv], **kwargs)
        self._procs.append(proc)
        return proc

    def end_all(self) -> None:
        for proc in self._procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self._procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
            for stream in (proc.stdout, proc.stderr):
                if stream:
                    stream.close()
        for log in self._logs:
            log.close()


@pytest.fixture
def processes():
    pool = ProcessPool()
    yield pool
    pool.end_all()


@pytest.fixture(scope="module")
def module_processes():
    pool = ProcessPool()
    yield pool
    pool.end_all()


@contextlib.contextmanager
def _test_node(name: str):
    """An rclpy node in the test process, on a context of its own."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"{name}_{os.getpid()}", context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_node():
    with _test_node("test_probe") as node:
        yield node


@pytest.fixture(scope="module")
def module_ros_node():
    with _test_node("test_module_probe") as node:
        yield node
