"""`ssm-vla bench policy`: per-stage batch-1 inference figures as one JSON object (timings are not asserted)."""

from __future__ import annotations

from cli_helpers import single_json_object, ssm_vla


def test_bench_policy_reports_every_stage_for_the_tiny_preset_and_its_baseline():
    done = ssm_vla("bench", "policy", "--no-compile", "--iterations", "3", "--threads", "1", "--json", timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)
    assert result["threads"] == 1 and set(result["policies"]) == {"tiny eager", "baseline_act eager"}
    for figures in result["policies"].values():
        for stage in ("encode_ms_per_image", "trunk_ms", "head_ms", "total_ms"):
            assert 0 < figures[stage]["p50"] <= figures[stage]["p99"]
    assert result["policies"]["tiny eager"]["denoise_steps"] == 10
    assert result["policies"]["baseline_act eager"]["head"] == "regression"
