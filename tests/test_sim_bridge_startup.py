"""A bridge interrupted while its first episode starts leaves nothing running behind it."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import pytest

pytestmark = pytest.mark.ros


class _InterruptedWait(threading.Event):
    """An Event whose wait is cut short by Ctrl-C, as a SIGINT in the node's constructor is."""

    def wait(self, timeout=None):
        raise KeyboardInterrupt


def test_a_sigint_before_the_first_episode_is_up_stops_the_sim_loop_and_closes_the_world(monkeypatch):
    import rclpy
    from piper_sim_bridge import sim_bridge_node
    from piper_sim_bridge.world import PiperWorld

    @dataclass
    class InterruptedRequest(sim_bridge_node._ResetRequest):
        done: threading.Event = field(default_factory=_InterruptedWait)

    worlds: list[PiperWorld] = []
    original_init = PiperWorld.__init__

    def remember(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        worlds.append(self)

    monkeypatch.setattr(sim_bridge_node, "_ResetRequest", InterruptedRequest)
    monkeypatch.setattr(PiperWorld, "__init__", remember)
    rclpy.init()  # the node joins the default context, as under `ros2 run`
    try:
        with pytest.raises(KeyboardInterrupt):
            sim_bridge_node.SimBridgeNode()
    finally:
        rclpy.try_shutdown()

    assert not [t for t in threading.enumerate() if t.name == "sim-loop"]
    assert len(worlds) == 1 and worlds[0].client is None
