"""`ssm-vla bench record --json`: one JSON object with the figures the issue asks for."""

from __future__ import annotations

import pytest
from cli_helpers import single_json_object, ssm_vla

pytestmark = pytest.mark.ros


def test_bench_record_reports_drops_cpu_and_bytes_per_topic_and_size():
    done = ssm_vla("bench", "record", "--json", "--duration", "0.5", timeout=180)
    assert done.returncode == 0, done.stderr
    result = single_json_object(done.stdout)
    assert {"drops_224", "drops_480", "recorder_cpu_percent", "bytes_per_s"} <= set(result)
    per_topic = result["per_topic_480"]
    assert sorted(per_topic) == ["cameras/scene/color/image_raw", "cameras/scene/depth/image_raw",
                                 "cameras/wrist/color/image_raw", "cameras/wrist/depth/image_raw"]
    assert all(v["published"] > 0 for v in per_topic.values())
    assert result["drops_480"] == sum(v["published"] - v["recorded"] for v in per_topic.values())
    assert result["bytes_per_s"] > 0
