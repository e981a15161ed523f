"""A cache of frozen-encoder features, so training does not re-encode every image every epoch.

Layout: <dataset>/features/<key>/episode_00000.safetensors with one (T, C, h, w) float16 tensor per
camera ("<camera>"), and <key>/features.json naming the encoder, its configuration and the dataset
episodes it covers. <key> is the encoder name plus a hash of its configuration, so two encoders (or
one encoder at two input sizes) never share a cache, and a changed encoder is never read as the old.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from ssm_vla.data.dataset import Dataset, DatasetError

Encode = Callable[[torch.Tensor], torch.Tensor]  # (B, 3, H, W) uint8 RGB -> (B, C, h, w) features


def cache_key(encoder_name: str, encoder_config: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(encoder_config, sort_keys=True).encode()).hexdigest()[:12]
    return f"{encoder_name}-{digest}"


class FeatureCache:
    """Features of every frame of every episode for one encoder; built once, then read by windows."""

    def __init__(self, dataset: Dataset, encoder_name: str, encoder_config: dict[str, Any]):
        self.dataset = dataset
        self.key = cache_key(encoder_name, encoder_config)
        self.root = dataset.root / "features" / self.key
        self.encoder_name, self.encoder_config = encoder_name, encoder_config
        self._loaded: dict[int, dict[str, torch.Tensor]] = {}

    def _file(self, episode: int) -> Path:
        return self.root / Path(self.dataset.episodes[episode]["file"]).name

    def complete(self) -> bool:
        return (self.root / "features.json").exists() and all(self._file(e).exists() for e in range(len(self.dataset)))

    def build(self, encode: Encode, batch_size: int = 32, progress: bool = True) -> Path:
        """Encode every frame not cached yet (an interrupted build resumes where it stopped)."""
        self.root.mkdir(parents=True, exist_ok=True)
        todo = [e for e in range(len(self.dataset)) if not self._file(e).exists()]
        frames = sum(self.dataset.episodes[e]["length"] * len(self.dataset.cameras) for e in todo)
        with tqdm(total=frames, desc=f"features {self.encoder_name}", unit="frame", disable=not progress) as bar:
            for episode in todo:
                arrays = self.dataset.load(episode)
                out = {}
                for camera in self.dataset.cameras:
                    images = torch.from_numpy(arrays[f"rgb.{camera}"]).permute(0, 3, 1, 2)
                    parts = []
                    for start in range(0, len(images), batch_size):
                        with torch.inference_mode():
                            features = encode(images[start:start + batch_size])
                        if not torch.isfinite(features).all():
                            raise DatasetError(f"{self.root}: encoder {self.encoder_name} gave NaN/Inf features "
                                               f"for episode {episode}, camera {camera}")
                        parts.append(features.to(torch.float16))
                        bar.update(len(features))
                    out[camera] = torch.cat(parts).contiguous()
                tmp = self._file(episode).with_suffix(".tmp")
                save_file(out, str(tmp))
                tmp.replace(self._file(episode))  # a killed build leaves no half-written episode
        shapes = {c: list(load_file(str(self._file(0)))[c].shape[1:]) for c in self.dataset.cameras}
        (self.root / "features.json").write_text(json.dumps(
            {"encoder": self.encoder_name, "config": self.encoder_config, "episodes": len(self.dataset),
             "feature_shape": shapes}, indent=1), encoding="utf-8")
        return self.root

    def frames(self, episode: int, camera: str, steps: np.ndarray) -> torch.Tensor:
        """Cached features (len(steps), C, h, w) as float32."""
        if episode not in self._loaded:
            file = self._file(episode)
            if not file.exists():
                raise DatasetError(f"{file}: no cached {self.encoder_name} features; build the cache first")
            self._loaded[episode] = load_file(str(file))
        return self._loaded[episode][camera][torch.as_tensor(steps)].float()
