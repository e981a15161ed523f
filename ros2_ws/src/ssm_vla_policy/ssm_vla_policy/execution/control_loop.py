"""A fixed-rate control thread: absolute deadlines, optional real-time priority (ROS-free).

A Python timer in an rclpy executor fires whenever the executor gets round to it, after whatever
callbacks are queued before it, so a 200 Hz command stream inherits every other callback's jitter.
This thread sleeps to absolute deadlines on the monotonic clock instead (late wake-ups do not
accumulate), and can run under SCHED_FIFO, the way ros2_control runs its update loop, so the
kernel wakes it ahead of ordinary work. A cycle that starts more than one period late is not
made up: the loop resumes from now and counts an overrun.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from collections.abc import Callable


def freeze_startup_objects() -> None:
    """Collect once, then put everything the process holds after start-up out of the collector's reach.

    Python's cyclic collector walks every tracked object of a generation: in the executor's process (rclpy, numpy,
    Pinocchio, Ruckig) a full collection takes about 30 ms and a middle one about 1 ms on dev-2c, and either can land
    inside a 5 ms control period. Frozen, the start-up objects are never walked again; collections see only what
    was made since, which takes microseconds. Call it once, after the node is built and before the loop starts.
    """
    gc.collect()
    gc.freeze()


class ControlLoop:
    def __init__(self, period_s: float, step: Callable[[], None], priority: int = 0, name: str = "control-loop"):
        if not period_s > 0:
            raise ValueError(f"control period must be positive, got {period_s}")
        if not 0 <= priority <= 99:
            raise ValueError(f"real-time priority must be 0 (off) or 1..99 (SCHED_FIFO), got {priority}")
        self.period_s = period_s
        self.priority = priority
        self.overruns = 0
        self.cycles = 0
        self.priority_error = ""  # why SCHED_FIFO could not be had (empty: it was, or was not asked for)
        self._step = step
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> ControlLoop:
        # A thread waiting for the GIL gets it after at most the switch interval (5 ms by default:
        # a whole control period). 0.5 ms bounds what other threads can delay a cycle by.
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        if self.priority:
            try:  # on Linux, pid 0 means this thread only
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            except (OSError, AttributeError) as exc:
                self.priority_error = f"SCHED_FIFO {self.priority} refused ({exc}); running at normal priority"
        deadline = time.monotonic()
        while not self._stop.is_set():
            self._step()
            self.cycles += 1
            deadline += self.period_s
            delay = deadline - time.monotonic()
            if delay < -self.period_s:
                self.overruns += 1
                deadline = time.monotonic()
            elif delay > 0:
                time.sleep(delay)
