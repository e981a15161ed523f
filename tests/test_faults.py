"""`ssm-vla faults --quick` over the running sim graph: the quick subset of the fault scenarios (the full suite
is opt-in, `ssm-vla faults --all`; docs/RELIABILITY.md)."""

from __future__ import annotations

import pytest
from cli_helpers import single_json_object, ssm_vla

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    done = ssm_vla("faults", "--quick", "--out", str(out), "--report", str(out / "report"), "--json", timeout=900)
    report = single_json_object(done.stdout)
    return done, report, out


def test_the_quick_subset_runs_each_of_its_scenarios_and_writes_the_table_and_plots(quick_run):
    done, report, out = quick_run
    assert set(report["scenarios"]) == {"camera_stops", "joint_states_stop", "chunk_nan"}, done.stderr[-2000:]
    assert (out / "faults.json").is_file()
    table = (out / "report" / "faults.md").read_text()
    assert "| camera_stops |" in table and "camera_stops.png" in table
    assert (out / "report" / "chunk_nan.png").stat().st_size > 1000


def test_without_joint_states_the_executor_sends_nothing_and_holds_within_the_watchdog(quick_run):
    _, report, _ = quick_run
    result = report["scenarios"]["joint_states_stop"]
    seen = (result["observed"], result["figures"].get("executor_states"))  # what the executor said, on a failure
    assert result["checks"]["silent_during_fault"], seen
    assert result["checks"]["held_in_time"], seen
    assert result["checks"]["moves_again"], seen


def test_without_a_camera_the_executor_holds_once_its_chunks_run_out_and_moves_again_after(quick_run):
    _, report, _ = quick_run
    result = report["scenarios"]["camera_stops"]
    assert result["checks"]["held_in_time"], result["observed"]
    assert result["checks"]["moves_again"], result["observed"]


def test_chunks_with_nan_are_refused_and_the_task_is_still_done_within_the_limits(quick_run):
    _, report, _ = quick_run
    result = report["scenarios"]["chunk_nan"]
    assert result["figures"]["chunks_rejected"] >= 5, result["observed"]
    assert any("NaN" in reason for reason in result["figures"]["refusals_seen"]), result["observed"]
    assert result["checks"]["within_limits"], result["observed"]
    assert result["checks"]["no_unexpected_exit"], result["observed"]
    if result["inconclusive"]:  # a machine too busy for the driver's 200 Hz fails the task by itself
        assert result["figures"]["state_watchdog_trips"] > 0 and result["verdict"] == "INCONCLUSIVE"
    else:
        assert result["checks"]["task_done"], result["observed"]
