"""What the SSM-VLA trains on: windows of a dataset with cached frozen features, the instruction's embedding and
the frozen F-LAM's tokens of the same window.

A window at step t (t = 0 .. length - 2 of an episode: every step with a next frame) holds:
- `features`: the frozen encoder's features of frames t-H+1 .. t of every camera (before frame 0: frame 0, as
  the dataset's windows pad), (cameras, H, C, g, g), from the dataset's feature cache;
- `language`: the MiniLM embedding of the instruction in force at t (384,), computed once per distinct text;
- `proprio` at t and `actions` t .. t+A-1 (raw; rows past the end repeat the last, `action_valid` false);
- stage 1: `current_rgb` (frame t), `next_rgb` / `next_depth` (frame t + vision.offset, clamped to the last
  frame: an episode ends at rest) of the vision camera, resized to vision.size once per episode;
- stage 2: `latent_tokens` (N, T) of the LAM window at t and `latent_valid`: the LAM has a window at t only
  when t + N*K lies inside the episode; later steps keep their action and vision targets, without a latent one.

LAM tokens come from `ssm-vla lam tokens` (ssm_vla.lam.tokens), exported once per (LAM checkpoint, dataset) into
DATASET/lam_tokens/<checkpoint hash>.safetensors and reused while the checkpoint's weights are the same.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file

from ssm_vla.config import to_mapping
from ssm_vla.frames import RGB_RESIZE, resize_rgb_uint8, resize_square
from ssm_vla.vla.config import VlaConfig, VlaError

TOKENS_DIR = "lam_tokens"


class VlaDataError(VlaError):
    """A dataset, token export or instruction that the VLA cannot train on (names the file and the cause)."""


def file_sha256(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def state_sha256(module: torch.nn.Module) -> str:
    """A hash of a module's weights (names, shapes, dtypes and values): what "the same encoder" means."""
    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


# ---------------------------------------------------------------------------------------------- features


def feature_cache_key(config: VlaConfig) -> dict[str, Any]:
    """The cache key of the VLA's frozen features: the same as a LAM's with the same encoder and size, so the
    tiny presets of both share one cache."""
    return {"image_encoder": to_mapping(config.inputs.image_encoder), "image_size": config.inputs.image_size,
            "resize": RGB_RESIZE}


def encode_images(encoder: torch.nn.Module, images: torch.Tensor, size: int) -> torch.Tensor:
    """(B, 3, H, W) uint8 RGB -> frozen features at `size` px: the one preparation of training and inference."""
    return encoder.encode(resize_square(images.float() / 255.0, size))


def feature_cache(dataset, config: VlaConfig, encoder: torch.nn.Module | None, progress: bool = True,
                  build: bool = True):
    """The FeatureCache of the VLA's encoder on `dataset` (built with `encoder` if missing and `build`)."""
    from ssm_vla.data.features import FeatureCache

    cache = FeatureCache(dataset, config.inputs.image_encoder.name, feature_cache_key(config))
    if build and not cache.complete():
        if encoder is None:
            raise VlaDataError(f"{cache.root}: the feature cache is incomplete and no encoder was given to build it")
        cache.build(lambda images: encode_images(encoder, images, config.inputs.image_size), batch_size=64,
                    progress=progress)
    return cache


# ---------------------------------------------------------------------------------------------- language


def dataset_instructions(dataset) -> list[str]:
    """Every distinct instruction of a dataset, in order of first appearance."""
    seen: dict[str, None] = {}
    for episode in dataset.episodes:
        for _, text in episode["instructions"]:
            seen.setdefault(text, None)
    return list(seen)


def embed_instructions(encoder, texts: list[str], where: str) -> dict[str, torch.Tensor]:
    """text -> (384,) embedding; "" (no instruction in force) -> zeros. Refuses a text longer than the encoder
    takes (it would be cut silently), naming `where` and the text."""
    out: dict[str, torch.Tensor] = {}
    for text in texts:
        if not text.strip():
            out[text] = torch.zeros(encoder.feature_dim)
            continue
        count, limit = encoder.token_count(text), encoder.config.max_length
        if count > limit:
            raise VlaDataError(f"{where}: the instruction {text[:60]!r}... has {count} tokens; the language encoder "
                               f"{encoder.name} takes at most {limit}")
        out[text] = encoder.encode(text)[0].cpu()
    return out


# ---------------------------------------------------------------------------------------------- LAM tokens


class LamTokens:
    """An `ssm-vla lam tokens` export opened for one dataset: tokens (N, T) of the LAM window at (episode, t)."""

    def __init__(self, path: str | Path, dataset) -> None:
        self.path = Path(path)
        index_path = self.path.with_suffix(".json")
        if not self.path.exists() or not index_path.exists():
            raise VlaDataError(f"{self.path}: missing LAM tokens ({self.path.name} and {index_path.name} are both "
                               "needed; export them with `ssm-vla lam tokens`)")
        try:
            self.index = json.loads(index_path.read_text(encoding="utf-8"))
            self.tensors = load_file(str(self.path))
        except (OSError, ValueError) as exc:
            raise VlaDataError(f"{self.path}: cannot read the LAM token export: {exc}") from None
        entries = self.index.get("episodes", [])
        if len(entries) != len(dataset.episodes) or any(
                e["length"] != d["length"] for e, d in zip(entries, dataset.episodes)):
            raise VlaDataError(f"{self.path}: the tokens are of another dataset ({len(entries)} episodes, "
                               f"from {self.index.get('dataset')}); {dataset.root} has {len(dataset.episodes)}")
        self.entries = entries
        for entry in entries:
            if entry["windows"] and entry["key"] not in self.tensors:
                raise VlaDataError(f"{self.path}: missing the tokens of episode {entry['index']} ({entry['key']})")
        self.future, self.stride = int(self.index["future"]), int(self.index["stride"])
        self.tokens_per_frame, self.codebook_size = int(self.index["tokens_per_frame"]), int(self.index["codebook_size"])

    def check(self, config: VlaConfig, where: str) -> None:
        """Refuse a LAM whose plan shape does not match the VLA's latent config, naming the field."""
        check_lam_shape(config, {"future": self.future, "stride": self.stride,
                                 "tokens_per_frame": self.tokens_per_frame, "codebook_size": self.codebook_size}, where)

    def at(self, episode: int, t: int) -> torch.Tensor | None:
        entry = self.entries[episode]
        if t >= entry["windows"]:
            return None
        return self.tensors[entry["key"]][t, 0].long()  # the LAM's first camera


def check_lam_shape(config: VlaConfig, lam: dict[str, int], where: str) -> None:
    """Refuse a LAM (its future, stride, tokens_per_frame, codebook_size) that does not match vla.latent."""
    z = config.latent
    bad = [f"the LAM's {name} is {lam[name]} but vla.latent.{name} is {getattr(z, name)}"
           for name in ("future", "stride", "tokens_per_frame", "codebook_size") if lam[name] != getattr(z, name)]
    if bad:
        raise VlaDataError(f"{where}: " + "; ".join(bad) + (" (the lam_one_frame ablation needs a LAM trained with "
                                                            "N = 1)" if lam["future"] != z.future else ""))


def read_lam(lam_run: str | Path):
    """(Checkpoint, LamConfig) of an F-LAM run, or VlaDataError naming the run and the problem."""
    from ssm_vla.lam.checkpoint import LamRunError, open_checkpoint
    from ssm_vla.lam.config import lam_config_from_mapping

    try:
        checkpoint = open_checkpoint(lam_run)
        return checkpoint, lam_config_from_mapping(checkpoint.config["lam"], where=f"{checkpoint.path}/config.json")
    except (LamRunError, ValueError) as exc:
        raise VlaDataError(f"--lam {lam_run}: {exc}") from None


def lam_shape(lam) -> dict[str, int]:
    return {"future": lam.future, "stride": lam.stride, "tokens_per_frame": lam.tokens_per_frame,
            "codebook_size": lam.quantizer.codebook_size}


def lam_checkpoint_key(checkpoint) -> str:
    """Which LAM weights made a token export: the checkpoint's model file hash and step."""
    return f"{file_sha256(checkpoint.path / 'model.safetensors')[:16]}-step{checkpoint.step}"


def ensure_lam_tokens(lam_run: str | Path, dataset, progress: bool = True, frozen=None) -> tuple[Path, dict]:
    """DATASET/lam_tokens/<key>.safetensors for this LAM checkpoint, exported now unless a previous export of the
    same checkpoint is there. Returns (path, the LAM's description for the VLA checkpoint)."""
    from ssm_vla.lam.checkpoint import LamRunError
    from ssm_vla.lam.tokens import export_tokens

    checkpoint, lam = read_lam(lam_run)
    key = lam_checkpoint_key(checkpoint)
    out = Path(dataset.root) / TOKENS_DIR / f"{key}.safetensors"
    if not (out.exists() and out.with_suffix(".json").exists()):
        tmp = out.with_name(f".tmp-{os.getpid()}-{out.name}")  # two runs exporting at once never share a file
        try:
            export_tokens(checkpoint.path, dataset.root, tmp, progress=progress, frozen=frozen)
        except LamRunError as exc:
            raise VlaDataError(f"--lam {lam_run}: {exc}") from None
        tmp.replace(out)  # the tensors first, the index last: an index always has its tensors
        tmp.with_suffix(".json").replace(out.with_suffix(".json"))
    codebook = load_file(str(checkpoint.path / "model.safetensors"))["quantizer.codebook"]
    codebook_id = "lam-" + hashlib.sha256(codebook.contiguous().numpy().tobytes()).hexdigest()[:12]
    description = {"run": str(Path(lam_run)), "checkpoint": str(checkpoint.path), "step": checkpoint.step,
                   "tokens": str(out), "codebook_id": codebook_id, "future": lam.future, "stride": lam.stride,
                   "tokens_per_frame": lam.tokens_per_frame, "codebook_size": lam.quantizer.codebook_size,
                   "cameras": list(lam.cameras)}
    return out, description


# ---------------------------------------------------------------------------------------------- windows


class VlaWindows(torch.utils.data.Dataset):
    """VLA training windows over the chosen episodes (see the module docstring)."""

    def __init__(self, dataset, config: VlaConfig, split: str | None, features, language: dict[str, torch.Tensor],
                 tokens: LamTokens | None = None, successful_only: bool = True) -> None:
        self.dataset, self.config, self.features, self.language, self.tokens = dataset, config, features, language, tokens
        missing = [c for c in config.inputs.cameras if c not in dataset.cameras]
        if missing:
            raise VlaDataError(f"{dataset.root}: the VLA reads camera(s) {missing}; the dataset has {dataset.cameras}")
        if config.uses_latent and tokens is None:
            raise VlaDataError(f"{dataset.root}: latent.enabled needs the F-LAM's tokens of this dataset (--lam)")
        self.episodes = dataset.select(split, successful_only)
        self.index = [(e, t) for e in self.episodes for t in range(max(0, dataset.episodes[e]["length"] - 1))]
        self._vision_frames: dict[int, dict[str, torch.Tensor]] = {}

    def vision_frames(self, episode: int) -> dict[str, torch.Tensor]:
        """The vision camera's frames of an episode at vision.size: RGB uint8 and the depth target (metres),
        resized once per episode rather than once per window."""
        if episode not in self._vision_frames:
            cfg, arrays = self.config, self.dataset.load(episode)
            cam, size = cfg.vision.camera, cfg.vision.size
            out = {"rgb": resize_rgb_uint8(torch.from_numpy(arrays[f"rgb.{cam}"]), size)}
            if cfg.predicts_depth:
                names = ({"depth": f"depth_mm.{cam}"} if cfg.vision.depth_target == "sensor" else
                         {"depth_mono": f"depth_mono.{cam}", "depth_sparse": f"depth_sparse_mm.{cam}"})
                for key, name in names.items():
                    if name not in arrays:
                        raise VlaDataError(f"{self.dataset.root}: episode {episode} has no {name!r} array; "
                                           "vision.depth_target 'pseudo' needs depth_mono.<camera> and "
                                           "depth_sparse_mm.<camera> (depth.py)")
                    value = torch.from_numpy(arrays[name].astype(np.float32))
                    if name.startswith(("depth_mm", "depth_sparse_mm")):
                        value = value / 1000.0
                    out[key] = resize_square(value, size, depth=True)
            self._vision_frames[episode] = out
        return self._vision_frames[episode]

    def __len__(self) -> int:
        return len(self.index)

    def chunk(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(actions (A, D) raw, valid (A,)) of window i, without reading any image."""
        episode, t = self.index[i]
        length = self.dataset.episodes[episode]["length"]
        rows = np.arange(t, t + self.config.action.horizon)
        return self.dataset.load(episode)["actions"][np.minimum(rows, length - 1)], rows < length

    def __getitem__(self, i: int) -> dict[str, Any]:
        cfg = self.config
        episode, t = self.index[i]
        arrays = self.dataset.load(episode)
        length = self.dataset.episodes[episode]["length"]
        history = np.clip(np.arange(t - cfg.inputs.history + 1, t + 1), 0, length - 1)
        actions, valid = self.chunk(i)
        instruction = self.dataset.instruction_at(episode, t)
        sample: dict[str, Any] = {
            "episode": episode, "t": t, "instruction": instruction,
            "features": torch.stack([self.features.frames(episode, c, history) for c in cfg.inputs.cameras]),
            "language": self.language[instruction],
            "proprio": torch.from_numpy(arrays["proprio"][t].astype(np.float32)),
            "actions": torch.from_numpy(actions.astype(np.float32)),
            "action_valid": torch.from_numpy(valid),
        }
        if cfg.uses_vision:
            frames = self.vision_frames(episode)
            nxt = min(t + cfg.vision.offset, length - 1)
            sample["current_rgb"], sample["next_rgb"] = frames["rgb"][t], frames["rgb"][nxt]
            for key in ("depth", "depth_mono", "depth_sparse"):
                if key in frames:
                    sample[f"next_{key}"] = frames[key][nxt]
        if cfg.uses_latent:
            tokens = self.tokens.at(episode, t)
            z = cfg.latent
            sample["latent_valid"] = tokens is not None
            sample["latent_tokens"] = tokens if tokens is not None else torch.zeros(z.future, z.tokens_per_frame,
                                                                                    dtype=torch.long)
        return sample


def check_depth(dataset, config: VlaConfig) -> None:
    """Refuse a dataset without sensor depth of the vision camera when depth supervision is on."""
    if not (config.predicts_depth and config.vision.depth_target == "sensor"):
        return
    cam = config.vision.camera
    for entry in dataset.episodes[: min(3, len(dataset.episodes))]:
        arrays = dataset.load(entry["index"])
        depth = arrays.get(f"depth_mm.{cam}")
        if depth is None or not bool((depth > 0).any()):
            raise VlaDataError(f"{dataset.root / entry['file']}: no depth for camera {cam!r} (all pixels without a "
                               "return); depth supervision is on: train with --ablation no_depth, or give a "
                               "pseudo-depth target (vla.vision.depth_target=pseudo)")
