"""Turns stream health into diagnostic statuses, the same way for every node."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus

from ssm_vla_ros.node_runtime import OK, STALE, WARN, diagnostic_status
from ssm_vla_policy.stream_monitor import StreamHealth


def stream_status(name: str, health: StreamHealth, max_age_s: float) -> DiagnosticStatus:
    values = {"received": health.received, "rate_hz": f"{health.rate_hz:.1f}"}
    if health.age_s is None:
        return diagnostic_status(STALE, name, "no message received yet", values)
    values["age_s"] = f"{health.age_s:.3f}"
    if health.age_s > max_age_s:
        return diagnostic_status(WARN, name, f"stale: last message {health.age_s:.2f} s ago", values)
    return diagnostic_status(OK, name, "receiving", values)
