"""The soak run's resource log: per-process memory and CPU from /proc, and the growth figures it reports."""

from __future__ import annotations

import os

import pytest
from ssm_vla_policy.faults.soak import ResourceLog, soak_scenarios
from ssm_vla_policy.process_stats import process_sample


def test_a_running_process_has_a_resident_set_and_cpu_time_and_a_gone_one_has_none():
    rss_mb, cpu_s = process_sample(os.getpid())
    assert rss_mb > 10 and cpu_s > 0
    assert process_sample(2**22 + 12345) is None  # above any pid this machine hands out


def test_growth_is_the_second_halfs_slope_per_hour_and_a_restarted_node_gets_a_series_of_its_own():
    log = ResourceLog()
    for t in range(0, 200, 10):  # 190 s: flat, then 0.01 MB/s
        log.samples.setdefault("executor", []).append((float(t), 100.0 + (t >= 100) * (t - 100) * 0.01, 0.5 * t))
    for t in range(5):  # a process that lived 4 s is still starting: no growth figure
        log.samples.setdefault("short", []).append((float(t), 50.0 + 10 * t, 0.1 * t))
    summary = log.summary()
    assert summary["executor"]["rss_growth_mb_per_hour_second_half"] == pytest.approx(0.01 * 3600, rel=0.1)
    assert summary["executor"]["cpu_mean_cores"] == pytest.approx(0.5)
    assert summary["short"]["rss_growth_mb_per_hour_second_half"] is None
    log._keys.clear()
    log.sample({"executor": os.getpid()}, 1.0)  # the same name, a new pid: a restart
    log.sample({"executor": os.getppid()}, 2.0)
    assert "executor (restart 1)" in log.samples


def test_the_soak_draws_only_faults_one_long_running_expert_graph_can_take():
    kinds = {s.fault for s in soak_scenarios()}
    assert "kill_policy" not in kinds and "stop_policy" not in kinds
    assert {"drop_joint_states", "chunk_nan", "sim_reset", "restart_executor"} <= kinds


def test_a_soak_violation_is_reported_with_its_episode_fault_and_time_from_the_fault():
    from ssm_vla_policy.faults.command_monitor import LimitViolation
    from ssm_vla_policy.faults.runner import FaultRun
    from ssm_vla_policy.faults.soak import where

    episodes = [{"episode": 1, "task": "open_drawer", "fault": "chunk_nan", "reset_at": 10.0,
                 "run": FaultRun(injected_at=11.0, cleared_at=12.0)},
                {"episode": 2, "task": "stack_blocks", "fault": "sim_reset_mid_motion", "reset_at": 20.0,
                 "run": FaultRun(injected_at=21.5, cleared_at=21.5)}]
    violation = LimitViolation(21.75, "jerk", 1, 760.5, 20.0)
    assert where(violation, episodes) == ("jerk of joint2: 760.5 > 20: episode 2 (stack_blocks, sim_reset_mid_motion), "
                                          "+0.25 s from the fault, which lasted 0.00 s")
    assert where(LimitViolation(10.5, "jerk", 6, 57.0, 5.0), episodes).endswith(
        "(open_drawer, chunk_nan), -0.50 s from the fault, which lasted 1.00 s")
