"""Encoder timings, for a later `ssm-vla bench encoders --json`: milliseconds per 224x224 image on this machine.

    python -m ssm_vla.encoders.bench [--threads 2] [--batch 1] [--repeats 10]

DINOv2 is timed with randomly initialised weights (no weights ship; the speed is the same).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable

import torch
from tqdm import tqdm


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up: first-call allocations and kernel selection
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def benchmark_encoders(threads: int = 2, batch: int = 1, repeats: int = 10, size: int = 224) -> dict[str, float]:
    """Median ms per image (per sentence, per image pair for LPIPS) of each encoder."""
    from ssm_vla.encoders import LPIPS, build_image_encoder, build_language_encoder
    from ssm_vla.encoders.dinov2 import DinoV2Encoder, build_backbone

    torch.set_num_threads(threads)
    images = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8)
    unit = images.float() / 255
    results: dict[str, float] = {}

    def dinov2(name: str) -> DinoV2Encoder:
        import tempfile
        from pathlib import Path

        from safetensors.torch import save_file

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "random.safetensors"
            save_file(build_backbone(name).state_dict(), str(path))
            return build_image_encoder(name, weights_path=str(path))

    def encoder(build: Callable[[], torch.nn.Module]) -> Callable[[], object]:
        enc = build()
        return lambda: enc.encode(images)

    def lpips(net: str) -> Callable[[], object]:
        model = LPIPS(net)
        return lambda: model(unit, unit.flip(-1))

    cases: dict[str, Callable[[], Callable[[], object]]] = {
        "efficientnet_lite0_stride16_ms": lambda: encoder(build_image_encoder),
        "efficientnet_lite0_stride32_ms": lambda: encoder(lambda: build_image_encoder(feature_level="stride32")),
        "dinov2_vits14_reg_ms": lambda: encoder(lambda: dinov2("dinov2_vits14_reg")),
        "dinov2_vitb14_reg_ms": lambda: encoder(lambda: dinov2("dinov2_vitb14_reg")),
        "lpips_alex_pair_ms": lambda: lpips("alex"),
        "lpips_vgg_pair_ms": lambda: lpips("vgg"),
    }
    for key, make in tqdm(cases.items(), desc="encoders", unit="encoder"):
        results[key] = _median_ms(make(), repeats) / batch
    minilm = build_language_encoder("minilm_l6", cache_size=0)  # no cache: time the model itself
    results["minilm_l6_sentence_ms"] = _median_ms(lambda: minilm.encode("pick up the red block"), repeats)
    cached = build_language_encoder("minilm_l6")
    results["minilm_l6_cached_ms"] = _median_ms(lambda: cached.encode("pick up the red block"), repeats)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="time the frozen encoders (ms per 224x224 image)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args(argv)
    print(json.dumps(benchmark_encoders(args.threads, args.batch, args.repeats), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
