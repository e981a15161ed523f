"""Batch-1 inference figures of a policy on this machine: what `ssm-vla bench policy` prints.

Each iteration is one control decision as the policy node makes it: a new frame of every camera arrives (random
pixels at the checkpoint's camera size), is encoded once (the older history frames come from the ring buffer),
and one trunk pass plus all Euler steps of the head produce a chunk. Figures are p50/p99 over the iterations
after a warm-up: encode_ms per image, trunk_ms, head_ms (all denoising steps), total_ms. A preset without a
checkpoint runs with random weights (timing only; the paper preset's DINOv2 too, since no weights ship offline).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ssm_vla.vla.config import vla_preset
from ssm_vla.vla.data import state_sha256
from ssm_vla.vla.model import NormStats, VlaModel, trainable_parameters
from ssm_vla.vla.policy import Frame, Policy, build_frozen_encoders
from ssm_vla.vla.spec import DeploymentSpec

CAMERA_SIZE = (128, 128)  # the sim's render size, what `ssm-vla collect --camera-size 128` records


def _random_dinov2_weights(name: str, directory: Path) -> str:
    from safetensors.torch import save_file

    from ssm_vla.encoders.dinov2 import build_backbone

    path = directory / f"{name}-random.safetensors"
    if not path.exists():
        save_file({k: v.contiguous() for k, v in build_backbone(name).state_dict().items()}, str(path))
    return str(path)


def preset_policy(name: str, device: str = "cpu", compile: bool = False) -> Policy:
    """A Policy of preset `name` with random weights (for timing), at the sim's camera size."""
    config = vla_preset(name)
    options = {}
    if config.inputs.image_encoder.name.startswith("dinov2"):
        options = {"weights_path": _random_dinov2_weights(config.inputs.image_encoder.name,
                                                          Path(tempfile.gettempdir()))}
    image_encoder, language_encoder = build_frozen_encoders(config, options)
    stats = NormStats.identity(config.inputs.proprio_dim, 7)
    model = VlaModel(config, stats).to(device).eval()
    spec = DeploymentSpec(
        cameras=config.inputs.cameras, camera_size=dict.fromkeys(config.inputs.cameras, CAMERA_SIZE),
        image_size=config.inputs.image_size, image_encoder=config.inputs.image_encoder.name,
        image_encoder_sha256=state_sha256(image_encoder), language_encoder=config.inputs.language_encoder,
        history=config.inputs.history, action_space="ee_delta@1", action_dim=7, horizon=config.action.horizon,
        control_period_s=0.1, normalization=stats, vision_camera=config.vision.camera if config.uses_vision else "",
        vision_size=config.vision.size if config.uses_vision else 0)
    return Policy(model, spec, image_encoder.to(device), language_encoder.to(device), f"preset {name}", compile)


def _quantiles(values: list[float]) -> dict[str, float]:
    return {"p50": round(float(np.percentile(values, 50)), 2), "p99": round(float(np.percentile(values, 99)), 2)}


def bench(policy: Policy, iterations: int = 50, warmup: int = 5, seed: int = 0,
          instruction: str = "open the drawer") -> dict[str, Any]:
    """p50/p99 per stage over `iterations` decisions (after `warmup` ones)."""
    rng = np.random.default_rng(seed)
    spec = policy.spec
    policy.reset()
    history: list[Frame] = []
    records: dict[str, list[float]] = {"encode_ms": [], "encode_ms_per_image": [], "trunk_ms": [], "head_ms": [],
                                       "total_ms": []}
    compile_s = None
    for i in range(warmup + iterations):
        frame = Frame(stamp_ns=i * 100_000_000,
                      rgb={c: rng.integers(0, 256, (*spec.camera_size[c], 3), dtype=np.uint8) for c in spec.cameras},
                      proprio=rng.normal(0.0, 0.1, 7))
        history = (history + [frame])[-spec.history:]
        before = policy.encoded_frames
        started = time.perf_counter()
        result = policy.infer(history, instruction)
        if i == 0:
            compile_s = time.perf_counter() - started
        if i < warmup:
            continue
        t = result.timings_ms
        images = max(1, policy.encoded_frames - before)
        records["encode_ms"].append(t["encode"])
        records["encode_ms_per_image"].append(t["encode"] / images)
        records["trunk_ms"].append(t["trunk"])
        records["head_ms"].append(t["head"])
        records["total_ms"].append(t["total"])
    out: dict[str, Any] = {key: _quantiles(values) for key, values in records.items()}
    out.update(images_per_decision=len(spec.cameras), denoise_steps=policy.config.action.denoise_steps,
               head=policy.config.action.head, params_trainable=trainable_parameters(policy.model),
               iterations=iterations, first_call_s=round(compile_s, 2))
    return out


def bench_policy(presets: list[str], checkpoint: str | None = None, iterations: int = 50, warmup: int = 5,
                 threads: int = 0, compile_modes: tuple[bool, ...] = (False, True), device: str = "cpu",
                 load=None) -> dict[str, Any]:
    """Figures for each preset (random weights) or the checkpoint, eager and compiled."""
    if threads:
        torch.set_num_threads(threads)
    out: dict[str, Any] = {"threads": torch.get_num_threads(), "device": device, "cpus": os.cpu_count(),
                           "torch": torch.__version__, "policies": {}}
    targets = [(f"checkpoint {checkpoint}", None)] if checkpoint else [(name, name) for name in presets]
    for label, preset in targets:
        for compiled in compile_modes:
            if preset is None:
                policy = (load or Policy.load)(checkpoint, device=device, compile=compiled)
            else:
                policy = preset_policy(preset, device, compile=compiled)
            out["policies"][f"{label} {'compiled' if compiled else 'eager'}"] = bench(policy, iterations, warmup)
    return out
