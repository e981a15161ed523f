"""When the policy node runs an inference, and the hand-off to its worker thread (ROS-free).

Replanning: the first observation after a reset is answered at once; after that every `replan_every`-th
observation counted from the last one sent to the model (the chunk in between keeps the arm going).
Hand-off: one slot, newest wins. A callback never waits for the model, and an observation never queues
behind a running inference: if the worker is busy, a newer job replaces the waiting one (counted as dropped).
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Generic, TypeVar

import numpy as np

T = TypeVar("T")


class ReplanSchedule:
    def __init__(self, replan_every: int) -> None:
        if replan_every < 1:
            raise ValueError(f"replan_every must be at least 1, got {replan_every}")
        self.replan_every = replan_every
        self._since: int | None = None  # observations since the last one sent to the model; None: none yet

    def due(self) -> bool:
        """Note one observation; True if it should go to the model."""
        if self._since is None or self._since + 1 >= self.replan_every:
            self._since = 0
            return True
        self._since += 1
        return False

    def reset(self) -> None:
        self._since = None


class NewestSlot(Generic[T]):
    """A one-item mailbox: put() replaces what is waiting (returns it), take() blocks for the next item."""

    def __init__(self) -> None:
        self._item: T | None = None
        self._changed = threading.Condition()
        self._closed = False

    def put(self, item: T) -> T | None:
        with self._changed:
            replaced, self._item = self._item, item
            self._changed.notify()
            return replaced

    def take(self, timeout_s: float | None = None) -> T | None:
        """The waiting item (None on timeout or once closed)."""
        with self._changed:
            self._changed.wait_for(lambda: self._item is not None or self._closed, timeout=timeout_s)
            item, self._item = self._item, None
            return item

    def clear(self) -> T | None:
        with self._changed:
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify_all()


class LatencyWindow:
    """The last `size` latencies (ms) and their percentiles, for diagnostics."""

    def __init__(self, size: int = 200) -> None:
        self._values: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()

    def add(self, ms: float) -> None:
        with self._lock:
            self._values.append(float(ms))

    def percentiles(self) -> dict[str, Any]:
        with self._lock:
            values = np.array(self._values)
        if not len(values):
            return {"count": 0}
        return {"count": len(values), "p50_ms": float(np.percentile(values, 50)),
                "p99_ms": float(np.percentile(values, 99)), "max_ms": float(values.max())}
