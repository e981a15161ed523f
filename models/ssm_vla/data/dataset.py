"""Datasets made from episode bags: one safetensors file per episode plus one JSON index.

Layout of a dataset directory:

    dataset.json                  the index: config, cameras and image sizes, action space, control
                                  period, one entry per episode (bag, tasks, instructions, success,
                                  length, split), normalisation statistics, the bags that were refused
    episodes/episode_00000.safetensors
        rgb.<camera>        (T, H, W, 3) uint8
        depth_mm.<camera>   (T, H, W) uint16 millimetres, 0 = no return
        proprio             (T, 7) float32: joint1..joint6 rad, gripper opening m
        actions             (T, action_dim) float32: executed actions (see episode_arrays.py)
        time_s              (T,) float64 since the episode's start
        subtask             (T,) int64
    features/<encoder>/...  frozen-encoder features, see features.py

Train/val split by episode (never by frame, so validation frames come from unseen episodes).
Statistics are computed over the training split's successful episodes, the data a policy learns from.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load_file, save_file
from tqdm import tqdm

from ssm_vla.action_space import DEFAULT_ACTION_SPACE, get_action_space
from ssm_vla.config import from_mapping
from ssm_vla.data.bags import BagError, check_episode, open_episode
from ssm_vla.data.episode_arrays import REQUIRED_TOPICS, EpisodeArrays, extract_episode, resolve_topic

FORMAT = "ssm_vla.dataset"
FORMAT_VERSION = 1
INDEX = "dataset.json"


class DatasetError(ValueError):
    """A dataset directory that cannot be used as asked (names the path and the problem)."""


@dataclass(frozen=True)
class DatasetConfig:
    action_space: str = DEFAULT_ACTION_SPACE
    control_period_s: float = 0.1  # the policy's step: one row of an action chunk
    val_fraction: float = 0.1
    split_seed: int = 0

    def __post_init__(self) -> None:
        get_action_space(self.action_space)
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise ValueError(f"control_period_s must be positive, got {self.control_period_s}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")


@dataclass
class BuildReport:
    out: Path
    episodes: int
    frames: int
    refused: list[str] = field(default_factory=list)  # one line per refused bag: file, topic, problem


def find_bags(root: str | Path) -> list[Path]:
    """Bag directories under root (a directory holding an .mcap file), sorted; root itself if it is one."""
    root = Path(root)
    if not root.exists():
        raise DatasetError(f"{root}: no such directory")
    if any(root.glob("*.mcap")):
        return [root]
    return sorted(p.parent for p in root.glob("*/*.mcap"))


def build_dataset(bag_paths: list[Path], out: str | Path, config: DatasetConfig | None = None,
                  progress: bool = True) -> BuildReport:
    """Convert bags into a dataset at `out`. Bad bags are refused with the reason; good ones are kept.

    A build that fails (no usable bag, an error, an interruption) leaves nothing behind: the episode files
    it wrote and the directories it made are removed, so the same command can simply be run again."""
    out = Path(out)
    if (out / INDEX).exists():
        raise DatasetError(f"{out}: already holds a dataset ({INDEX}); choose another directory")
    made = [p for p in (out, out / "episodes") if not p.exists()]  # what a failed build must take back
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    try:
        return _build(bag_paths, out, config or DatasetConfig(), progress, written)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        for directory in reversed(made):
            if directory.exists() and not any(directory.iterdir()):
                directory.rmdir()
        raise


def _build(bag_paths: list[Path], out: Path, config: DatasetConfig, progress: bool,
           written: list[Path]) -> BuildReport:
    refused: list[str] = []
    entries: list[dict[str, Any]] = []
    numeric: list[tuple[np.ndarray, np.ndarray]] = []  # (actions, proprio) per episode, for the statistics
    camera_info: dict = {}
    cameras: dict[str, list[int]] | None = None
    for path in tqdm(bag_paths, desc="bags -> dataset", unit="bag", disable=not progress):
        try:
            episode = open_episode(path)
            required = [resolve_topic(episode.topics, t, str(path)) for t in REQUIRED_TOPICS]
            problems = check_episode(episode, required, topics=required)
            if problems:
                refused.extend(str(p) for p in problems)
                continue
            arrays = extract_episode(episode, config.control_period_s, config.action_space)
        except BagError as exc:
            refused.append(str(exc))
            continue
        sizes = {c: list(v.shape[1:3]) for c, v in arrays.rgb.items()}
        if cameras is None:
            cameras = sizes
        elif sizes != cameras:
            refused.append(str(BagError(episode.path, f"camera set / image sizes {sizes} differ from the "
                                                      f"dataset's {cameras}")))
            continue
        index = len(entries)
        file = f"episodes/episode_{index:05d}.safetensors"
        written.append(out / file)
        save_file(_tensors(arrays), str(out / file))
        meta = arrays.metadata
        entries.append({
            "index": index, "file": file, "bag": str(episode.path), "bag_state": episode.state,
            "tasks": list(meta.tasks), "instructions": _runs(arrays.instruction), "success": meta.success,
            "failure_reason": meta.failure_reason, "variant": meta.variant, "seed": meta.seed,
            "source": meta.source, "length": arrays.length,
        })
        numeric.append((arrays.actions, arrays.proprio))
        camera_info = camera_info or arrays.camera_info
    if not entries:
        # One line (the CLI shows the first): each refused bag's reason, the first few in full.
        shown = "; ".join(refused[:3]) + (f"; and {len(refused) - 3} more" if len(refused) > 3 else "")
        raise DatasetError(f"{out}: no usable episode among {len(bag_paths)} bag(s), nothing written: {shown}")
    splits = split_episodes(len(entries), config.val_fraction, config.split_seed)
    for entry, split in zip(entries, splits):
        entry["split"] = split
    learn = [n for n, e in zip(numeric, entries) if e["split"] == "train" and e["success"]]
    learn = learn or numeric  # no successful training episode: use them all
    index = {
        "format": FORMAT, "version": FORMAT_VERSION, "config": asdict(config),
        "action_space": config.action_space, "action_labels": list(get_action_space(config.action_space).labels),
        "control_period_s": config.control_period_s, "cameras": cameras,
        "camera_info": camera_info,
        "stats": {"actions": statistics(np.concatenate([a for a, _ in learn])),
                  "proprio": statistics(np.concatenate([p for _, p in learn]))},
        "episodes": entries, "refused": refused,
    }
    (out / INDEX).write_text(json.dumps(index, indent=1), encoding="utf-8")
    return BuildReport(out, len(entries), sum(e["length"] for e in entries), refused)


def _tensors(arrays: EpisodeArrays) -> dict[str, np.ndarray]:
    tensors = {f"rgb.{c}": v for c, v in arrays.rgb.items()}
    tensors.update({f"depth_mm.{c}": v for c, v in arrays.depth_mm.items()})
    tensors.update(proprio=arrays.proprio.astype(np.float32), actions=arrays.actions.astype(np.float32),
                   time_s=arrays.time_s.astype(np.float64), subtask=arrays.subtask.astype(np.int64))
    return {k: np.ascontiguousarray(v) for k, v in tensors.items()}


def _runs(values: list[str]) -> list[list]:
    """[[first_step, value], ...]: per-step instructions without repeating them every step."""
    runs: list[list] = []
    for step, value in enumerate(values):
        if not runs or runs[-1][1] != value:
            runs.append([step, value])
    return runs


def split_episodes(count: int, val_fraction: float, seed: int) -> list[str]:
    """'train'/'val' per episode; at least one of each once there are two episodes and val_fraction > 0."""
    n_val = min(count - 1, max(1, round(count * val_fraction))) if count > 1 and val_fraction > 0 else 0
    order = np.random.default_rng(seed).permutation(count)
    val = set(order[:n_val].tolist())
    return ["val" if i in val else "train" for i in range(count)]


def statistics(values: np.ndarray) -> dict[str, list[float]]:
    values = np.asarray(values, dtype=np.float64)
    return {
        "mean": values.mean(0).tolist(), "std": values.std(0).tolist(), "min": values.min(0).tolist(),
        "max": values.max(0).tolist(), "q01": np.quantile(values, 0.01, axis=0).tolist(),
        "q99": np.quantile(values, 0.99, axis=0).tolist(),
    }


class Dataset:
    """A dataset directory opened for reading: the index, and episodes loaded on demand."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        path = self.root / INDEX
        if not path.exists():
            raise DatasetError(f"{self.root}: not a dataset (no {INDEX}); build one with `ssm-vla dataset build`")
        try:
            self.index = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}: not valid JSON: {exc}") from None
        if self.index.get("format") != FORMAT or self.index.get("version") != FORMAT_VERSION:
            raise DatasetError(f"{path}: format {self.index.get('format')!r} version {self.index.get('version')!r}, "
                               f"expected {FORMAT!r} version {FORMAT_VERSION}")
        self.config = from_mapping(DatasetConfig, self.index["config"])
        self.episodes: list[dict] = self.index["episodes"]
        self.cameras: list[str] = list(self.index["cameras"])
        self._cache: dict[int, dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.episodes)

    def load(self, index: int) -> dict[str, np.ndarray]:
        """All arrays of one episode (cached: episodes are small at policy resolution)."""
        if not 0 <= index < len(self.episodes):
            raise DatasetError(f"{self.root}: no episode {index} (the dataset has {len(self.episodes)})")
        if index not in self._cache:
            file = self.root / self.episodes[index]["file"]
            try:
                self._cache[index] = load_file(str(file))
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{file}: cannot read episode {index}: {exc}") from None
        return self._cache[index]

    def instruction_at(self, index: int, step: int) -> str:
        text = ""
        for first, value in self.episodes[index]["instructions"]:
            if first > step:
                break
            text = value
        return text

    def select(self, split: str | None = None, successful_only: bool = True) -> list[int]:
        return [e["index"] for e in self.episodes
                if (split is None or e["split"] == split) and (e["success"] or not successful_only)]

    def info(self) -> dict[str, Any]:
        per_task: dict[str, dict[str, Any]] = {}
        for e in self.episodes:
            key = " -> ".join(e["tasks"])
            t = per_task.setdefault(key, {"episodes": 0, "successes": 0, "frames": 0})
            t["episodes"] += 1
            t["successes"] += bool(e["success"])
            t["frames"] += e["length"]
        for t in per_task.values():
            t["success_rate"] = round(t["successes"] / t["episodes"], 4)
        successes = sum(bool(e["success"]) for e in self.episodes)
        return {
            "path": str(self.root), "episodes": len(self.episodes), "frames": sum(e["length"] for e in self.episodes),
            "successes": successes, "success_rate": round(successes / len(self.episodes), 4),
            "splits": {s: sum(e["split"] == s for e in self.episodes) for s in ("train", "val")},
            "action_space": self.index["action_space"], "control_period_s": self.index["control_period_s"],
            "cameras": self.index["cameras"], "per_task": per_task, "refused_bags": len(self.index["refused"]),
        }
