"""The fixed-rate control thread: absolute deadlines, overruns, real-time priority."""

from __future__ import annotations

import itertools
import os
import threading
import time

import pytest

from ssm_vla_policy.execution.control_loop import ControlLoop


def run_for(loop: ControlLoop, seconds: float) -> None:
    loop.start()
    time.sleep(seconds)
    loop.stop()


def test_cycles_keep_the_rate_on_absolute_deadlines():
    stamps = []
    run_for(ControlLoop(0.005, lambda: stamps.append(time.monotonic())), 0.5)
    # Deadlines do not drift: about 100 cycles in 0.5 s, even though each sleep wakes a little late.
    assert 90 <= len(stamps) <= 101
    assert (stamps[-1] - stamps[0]) / (len(stamps) - 1) == pytest.approx(0.005, rel=0.05)


def test_a_slow_cycle_is_counted_as_an_overrun_and_not_made_up():
    calls = []

    def step():
        calls.append(time.monotonic())
        if len(calls) == 3:
            time.sleep(0.05)  # ten periods

    loop = ControlLoop(0.005, step)
    run_for(loop, 0.2)
    assert loop.overruns == 1
    gaps = [b - a for a, b in itertools.pairwise(calls[3:])]
    assert max(gaps) < 0.004 * 3  # no burst of catch-up cycles after the slow one... and no long gap either


def test_stop_ends_the_thread():
    loop = ControlLoop(0.005, lambda: None).start()
    assert loop.running
    loop.stop()
    assert not loop.running


def test_a_bad_period_or_priority_is_refused():
    with pytest.raises(ValueError, match="period"):
        ControlLoop(0.0, lambda: None)
    with pytest.raises(ValueError, match="priority"):
        ControlLoop(0.005, lambda: None, priority=120)


def test_the_thread_runs_under_sched_fifo_when_the_system_allows_it():
    seen = []
    loop = ControlLoop(0.005, lambda: seen.append(os.sched_getscheduler(0)), priority=10)
    run_for(loop, 0.05)
    if loop.priority_error:  # no CAP_SYS_NICE here: the loop says so and runs normally
        assert "refused" in loop.priority_error and seen[0] == os.SCHED_OTHER
    else:
        assert seen[0] == os.SCHED_FIFO
    assert threading.current_thread().name == "MainThread" and os.sched_getscheduler(0) == os.SCHED_OTHER
