"""`ssm-vla vla bench` (also `ssm-vla bench policy`): per-stage batch-1 inference figures as one JSON object.
Timings are not asserted. The benchmark runs with every ROS package hidden: it needs only models/."""

from __future__ import annotations

from cli_helpers import single_json_object, ssm_vla, without_ros


def test_the_policy_benchmark_reports_every_stage_for_the_tiny_preset_and_its_baseline_without_ros(tmp_path):
    done = without_ros("vla", "bench", "--no-compile", "--iterations", "3", "--threads", "1", "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    result = single_json_object(done.stdout)
    assert result["threads"] == 1 and set(result["policies"]) == {"tiny eager", "baseline_act eager"}
    for figures in result["policies"].values():
        for stage in ("encode_ms_per_image", "trunk_ms", "head_ms", "total_ms"):
            assert 0 < figures[stage]["p50"] <= figures[stage]["p99"]
    assert result["policies"]["tiny eager"]["denoise_steps"] == 10
    assert result["policies"]["baseline_act eager"]["head"] == "regression"


def test_bench_policy_is_the_same_benchmark_and_names_a_checkpoint_it_cannot_load(tmp_path):
    done = ssm_vla("bench", "policy", "--no-compile", "--ckpt", str(tmp_path / "nothing"), timeout=120)
    assert done.returncode == 2 and str(tmp_path / "nothing") in done.stderr, done.stderr[-2000:]
