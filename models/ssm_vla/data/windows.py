"""Training windows: what Farsighted-LAM and SSM-VLA read at one time step t of an episode.

A window at step t holds (steps are control periods; K = keyframe stride, N = future keyframes):
- history:  frames t-H+1 .. t (H = history, the current frame last; the SSM-VLA input s_{t-H:t})
- next:     frame t+1 (VisualCoT's target)
- future:   frames t+K, t+2K, .. t+NK (the N keyframes Farsighted-LAM encodes; the paper: N = 3 on CALVIN)
- actions:  A executed actions from step t (the action chunk target), normalised if asked
- proprio at t, the instruction in force at t, and the episode's task

Windows need real frames: t+NK must lie inside the episode; there is no padding of the future
(a reconstruction target that repeats the last frame teaches the LAM that nothing moves). History
before the first frame repeats frame 0, and action rows past the end repeat the last row with
`action_valid` false, as ACT and Seer pad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ssm_vla.data.dataset import Dataset, DatasetError


@dataclass(frozen=True)
class WindowSpec:
    history: int = 2  # H: frames up to and including t
    future: int = 3  # N: keyframes t+K .. t+NK
    stride: int = 3  # K: steps between keyframes
    chunk: int = 10  # A: action rows from t

    def __post_init__(self) -> None:
        for name in ("history", "future", "stride", "chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"window {name} must be >= 1, got {getattr(self, name)}")

    @property
    def reach(self) -> int:
        """Steps past t a window needs frames for."""
        return max(self.future * self.stride, 1)


def window_starts(length: int, spec: WindowSpec) -> np.ndarray:
    """The steps t of an episode of `length` steps at which a full window exists."""
    return np.arange(0, max(0, length - spec.reach))


class WindowDataset(torch.utils.data.Dataset):
    """Windows over the chosen episodes of a dataset, as torch tensors.

    Images: uint8 (.., H, W, 3) RGB and float32 depth in metres (.., H, W), one entry per camera.
    With `features` (a FeatureCache), each part also carries its cached frozen-encoder features
    (`<part>.features.<camera>`, float32 (.., C, h, w)), so models skip the encoder.
    """

    def __init__(self, dataset: Dataset, spec: WindowSpec, split: str | None = "train", cameras=None,
                 successful_only: bool = True, normalise_actions: bool = True, features=None):
        self.dataset = dataset
        self.spec = spec
        self.cameras = list(cameras or dataset.cameras)
        unknown = [c for c in self.cameras if c not in dataset.cameras]
        if unknown:
            raise DatasetError(f"{dataset.root}: no camera(s) {unknown}; the dataset has {dataset.cameras}")
        self.episodes = dataset.select(split, successful_only)
        self.features = features
        self.index: list[tuple[int, int]] = [
            (e, int(t)) for e in self.episodes for t in window_starts(dataset.episodes[e]["length"], spec)]
        stats = dataset.index["stats"]["actions"]
        self._mean = np.asarray(stats["mean"], dtype=np.float32) if normalise_actions else None
        self._std = np.maximum(np.asarray(stats["std"], dtype=np.float32), 1e-6) if normalise_actions else None

    def __len__(self) -> int:
        return len(self.index)

    def normalise(self, actions: np.ndarray) -> np.ndarray:
        return actions if self._mean is None else (actions - self._mean) / self._std

    def denormalise(self, actions: np.ndarray) -> np.ndarray:
        return actions if self._mean is None else actions * self._std + self._mean

    def __getitem__(self, i: int) -> dict:
        episode, t = self.index[i]
        arrays = self.dataset.load(episode)
        length = self.dataset.episodes[episode]["length"]
        spec = self.spec
        history = np.clip(np.arange(t - spec.history + 1, t + 1), 0, length - 1)
        future = t + spec.stride * np.arange(1, spec.future + 1)
        rows = np.arange(t, t + spec.chunk)
        valid = rows < length
        actions = arrays["actions"][np.minimum(rows, length - 1)]
        sample = {
            "episode": episode, "t": t, "instruction": self.dataset.instruction_at(episode, t),
            "task": " -> ".join(self.dataset.episodes[episode]["tasks"]),
            "proprio": torch.from_numpy(arrays["proprio"][t].copy()),
            "actions": torch.from_numpy(self.normalise(actions).astype(np.float32)),
            "action_valid": torch.from_numpy(valid),
        }
        frames = {"history": history, "next": np.array([t + 1]), "future": future}
        for camera in self.cameras:
            for part, steps in frames.items():
                if self.features is not None:  # the encoder's input; the frames stay: they are targets
                    sample[f"{part}.features.{camera}"] = self.features.frames(episode, camera, steps)
                sample[f"{part}.rgb.{camera}"] = torch.from_numpy(arrays[f"rgb.{camera}"][steps].copy())
                depth = arrays[f"depth_mm.{camera}"][steps].astype(np.float32) / 1000.0
                sample[f"{part}.depth.{camera}"] = torch.from_numpy(depth)
        return sample
