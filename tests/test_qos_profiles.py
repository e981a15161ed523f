"""Every stream on the graph takes its QoS from ssm_vla_policy/qos.py, never from a bare queue depth."""

from __future__ import annotations

import ast
from pathlib import Path

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from ssm_vla_ros import qos

SOURCES = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
QOS_POSITION = {"create_publisher": 2, "create_subscription": 3}  # (type, topic, [callback,] qos)


def _bare_depths() -> list[str]:
    found = []
    for path in sorted(SOURCES.rglob("*.py")):
        if "build" in path.parts or "install" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in QOS_POSITION:
                position = QOS_POSITION[node.func.attr]
                given = node.args[position] if len(node.args) > position else next(
                    (k.value for k in node.keywords if k.arg == "qos_profile"), None)
                if isinstance(given, ast.Constant):
                    found.append(f"{path.relative_to(SOURCES)}:{node.lineno}: {ast.unparse(given)}")
    return found


def test_no_publisher_or_subscription_in_the_workspace_gives_a_bare_depth():
    assert _bare_depths() == []


def test_camera_streams_are_best_effort_and_what_moves_the_arm_is_reliable():
    assert qos.SENSOR_DATA.reliability == ReliabilityPolicy.BEST_EFFORT
    for profile in (qos.COMMANDS, qos.DRIVER_FEEDBACK, qos.LATCHED):
        assert profile.reliability == ReliabilityPolicy.RELIABLE
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_the_policy_only_ever_takes_the_newest_observation():
    assert qos.NEWEST_OBSERVATION.depth == 1
