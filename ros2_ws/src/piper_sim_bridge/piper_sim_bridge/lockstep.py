"""Lock-step timing: sim time moves on only when the awaited streams have answered it.

In lock-step mode the bridge runs as fast as the graph allows, never faster. Before leaving sim
time t it waits until every awaited stream has delivered a message stamped at or after t: the
executor's joint command for every tick, and/or the policy's answer for every camera frame (its
chunk, or its PolicyStatus saying it passed the frame over). With `chunk_receipt`, a frame the
policy answered with a chunk counts as answered only once the executor says it has that chunk
(chunk_receipts): the chunk and the bridge's next ticks travel different paths, and a chunk that
reached the executor a tick late would be applied a tick late. With `episode` it also waits, after
the status that starts an episode or a subtask, for the policy to say it has taken it in
(PolicyStatus.episode_id, subtask, as one growing key).
A slow machine then takes longer in wall time but produces the same episode.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

STREAMS = ("joint_command", "action_chunk", "episode", "chunk_receipt")
# What the barrier records; "policy_chunk" is the newest frame the policy answered with a chunk.
RECORDS = ("joint_command", "action_chunk", "episode", "chunk_receipt", "policy_chunk")
_EPSILON_S = 1e-6  # stamps round-trip through builtin_interfaces/Time (integer nanoseconds)


class StampBarrier:
    """Latest stamp seen per stream, and waits for streams to reach a time. Thread-safe."""

    def __init__(self, streams=RECORDS):
        self._latest = {s: float("-inf") for s in streams}
        self._changed = threading.Condition()

    def note(self, stream: str, stamp_s: float) -> None:
        with self._changed:
            if stamp_s > self._latest[stream]:
                self._latest[stream] = stamp_s
                self._changed.notify_all()

    def reached(self, stream: str, time_s: float) -> bool:
        with self._changed:
            return self._latest[stream] >= time_s - _EPSILON_S

    def answered(self, time_s: float, receipt: bool) -> bool:
        """The policy is done with the frame at time_s; with `receipt`, a chunk it sent for it reached the executor."""
        with self._changed:
            return self._answered(time_s, receipt)

    def _answered(self, time_s: float, receipt: bool) -> bool:
        latest, t = self._latest, time_s - _EPSILON_S
        if latest["action_chunk"] < t:
            return False
        return not receipt or latest["policy_chunk"] < t or latest["chunk_receipt"] >= t

    def wait(self, stream: str, time_s: float, timeout_s: float, cancelled=lambda: False) -> bool:
        """Block until `stream` reaches `time_s`; False on timeout or when cancelled() turns true."""
        return self._wait_until(lambda: self._latest[stream] >= time_s - _EPSILON_S, timeout_s, cancelled)

    def wait_answered(self, time_s: float, receipt: bool, timeout_s: float, cancelled=lambda: False) -> bool:
        """Block until `answered(time_s, receipt)`; False on timeout or when cancelled() turns true."""
        return self._wait_until(lambda: self._answered(time_s, receipt), timeout_s, cancelled)

    def _wait_until(self, done: Callable[[], bool], timeout_s: float, cancelled) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: done() or cancelled(), timeout=timeout_s) and not cancelled()

    def reset(self) -> None:
        with self._changed:
            for stream in self._latest:
                self._latest[stream] = float("-inf")
            self._changed.notify_all()
