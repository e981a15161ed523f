"""Export the latent action tokens of a dataset: the targets the SSM-VLA learns to predict.

    export_tokens("runs/lam-tiny", "datasets/A", "tokens.safetensors")   # + tokens.json

FILE.safetensors holds one tensor per episode that has windows, `episode_<index:05d>`, of shape
(W, C, N, T): W windows, C cameras (the LAM's `cameras`, in the order the JSON lists), N latent actions
z_{t+K} .. z_{t+NK}, T tokens per frame; dtype uint8 (int16 if the codebook has more than 256 codes). Row t is the
window at step t (t = 0 .. length - N*K - 1: a window needs all its keyframes inside the episode), so the VLA's
target at step t is row t. FILE.json: format, version, checkpoint and its step, dataset, codebook_size, N (future),
K (stride), tokens_per_frame, cameras, dtype, and per episode its key, index, length, windows, split, success
(failed episodes are exported too; filter on `success`). Decode tokens with `LatentActionModel.decode_tokens`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from ssm_vla.lam.checkpoint import LamRunError
from ssm_vla.lam.train import dataset_with_features, encode_tokens, load_lam, open_windows
from ssm_vla.training.data import subset_loader

FORMAT = "ssm_vla.lam_tokens"
FORMAT_VERSION = 1


def export_tokens(ckpt: str | Path, data: str | Path, out: str | Path, progress: bool = True, batch: int = 64,
                  frozen=None) -> dict[str, Any]:
    out = Path(out)
    if out.suffix != ".safetensors":
        raise LamRunError(f"{out}: tokens are written as safetensors; name it FILE.safetensors")
    module, checkpoint = load_lam(ckpt, frozen=frozen)
    cfg = module.config
    dataset, cache = dataset_with_features(module, data, progress)
    windows = open_windows(dataset, cfg, split=None, cache=cache, successful_only=False)
    tokens, _, _ = encode_tokens(module, subset_loader(windows, list(range(len(windows))), batch, 0))
    dtype = torch.uint8 if cfg.quantizer.codebook_size <= 256 else torch.int16
    per_episode: dict[int, list[int]] = {}
    for row, (episode, t) in enumerate(windows.index):
        per_episode.setdefault(episode, []).append(row)
        if t != len(per_episode[episode]) - 1:  # rows are t = 0, 1, 2, ... per episode
            raise LamRunError(f"{dataset.root}: windows of episode {episode} are not contiguous from step 0")
    tensors = {f"episode_{e:05d}": tokens[rows].to(dtype).contiguous() for e, rows in per_episode.items()}
    entries = [{"key": f"episode_{e['index']:05d}" if e["index"] in per_episode else None, "index": e["index"],
                "length": e["length"], "windows": len(per_episode.get(e["index"], [])), "split": e["split"],
                "success": e["success"]} for e in dataset.episodes]
    index = {
        "format": FORMAT, "version": FORMAT_VERSION, "checkpoint": str(checkpoint.path), "step": checkpoint.step,
        "dataset": str(dataset.root), "codebook_size": cfg.quantizer.codebook_size, "future": cfg.future,
        "stride": cfg.stride, "tokens_per_frame": cfg.tokens_per_frame, "cameras": list(cfg.cameras),
        "dtype": str(dtype).removeprefix("torch."),
        "layout": "episode_XXXXX: (windows, cameras, future, tokens_per_frame); row t = the window at step t, "
                  "tokens of z_(t+K) .. z_(t+N*K)",
        "episodes": entries,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(out), metadata={"format": FORMAT, "version": str(FORMAT_VERSION)})
    index_path = out.with_suffix(".json")
    index_path.write_text(json.dumps(index, indent=1), encoding="utf-8")
    return {"tokens": str(out), "index": str(index_path), "episodes": len(tensors), "windows": int(tokens.shape[0]),
            "shape_per_window": list(tokens.shape[1:]), "dtype": index["dtype"],
            "codebook_size": cfg.quantizer.codebook_size}
