"""`ssm-vla bench transport` runs end to end and prints finite figures (the goal values live in
docs/BENCHMARKS.md, not here)."""

import math

import pytest

from cli_helpers import single_json_object, ssm_vla

pytestmark = pytest.mark.ros


def test_bench_transport_json_has_finite_latency_figures():
    done = ssm_vla("bench", "transport", "--json", "--duration", "2", "--shm-only", timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)
    for key in ("latency_p50_ms", "latency_p99_ms"):
        assert math.isfinite(result[key]) and result[key] > 0
    assert result["frame_sets_nominal"] == 60 and 0 < result["observations_expected"] <= 61
    assert 0 < result["observations_received"] <= result["observations_expected"] + 1
    assert result["observation_size"] == "480x640"
    assert "latency_p99_ms_no_shm" not in result
