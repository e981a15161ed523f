"""Training a Farsighted-LAM on a dataset: the loop, validation, checkpoints, curves and the final figures.

    lam, train = resolve_run_config("tiny", sets=["lam.future=1", "train.val_every=50"], steps=2000)
    result = train_lam(lam, train, data="datasets/A", run_dir="runs/lam-tiny")     # TrainResult
    result.figures["val_psnr_rgb"], result.figures["action_probe_r2"]

Configuration (docs/LAM.md "Training"): a run is a LamConfig (the model, its losses, AdamW and the schedule:
`optim.total_steps` and `optim.batch_size` live there because the cosine schedule reads them) and a TrainConfig
(how the loop runs). `--config` names a preset (`tiny`, `paper`) or a YAML file `{preset: NAME, lam: {...},
train: {...}}`; `--set lam.a.b=VALUE` / `--set train.x=VALUE` override single fields (VALUE parsed as YAML);
`--ablation one_frame|no_depth` applies `ABLATIONS`; `--steps S` sets `lam.optim.total_steps`.

Data parallel: under `torchrun --nproc_per_node=K` (WORLD_SIZE > 1) the same call initialises torch.distributed
(gloo on CPU, nccl on CUDA), wraps the LamModule in DistributedDataParallel and gives each rank its share of
every global batch (`optim.batch_size` is the global batch). Only rank 0 logs, validates, shows progress and
writes checkpoints. The quantiser all-reduces its EMA statistics (quantizer.py), so the codebooks stay equal.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tqdm import tqdm

from ssm_vla.action_space import get_action_space
from ssm_vla.config import ConfigError, from_mapping, to_mapping
from ssm_vla.lam.checkpoint import (
    CHECKPOINTS,
    LAST,
    LamRunError,
    flatten_optimizer_state,
    open_checkpoint,
    write_checkpoint,
)
from ssm_vla.lam.config import (
    ABLATIONS,
    PRESETS,
    LamConfig,
    LamConfigError,
    LamError,
    lam_config_from_mapping,
    lam_preset,
)
from ssm_vla.lam.losses import LamLossError
from ssm_vla.lam.module import LamModule, _resize, frames_from_batch
from ssm_vla.lam.probe import RIDGE_GRID, ProbeResult, action_probe_from_tokens
from ssm_vla.lam.schedule import build_optimizer, build_scheduler


class LamTrainingError(LamError):
    """Training stopped (a NaN/Inf loss or gradient, ...): names the step and the cause, and the last good checkpoint."""


@dataclass(frozen=True)
class TrainConfig:
    """How the training loop runs (the model, losses, optimiser, batch size and step count are in LamConfig)."""

    val_every: int = 100  # steps between validations (and curve updates); the last step always validates
    val_batches: int = 8  # batches of validation windows, spread evenly over the val split; 0 = all windows
    checkpoint_every: int = 200  # steps between checkpoints; the last step always writes one
    keep_checkpoints: int = 3  # newest checkpoints kept (0 = all)
    seed: int = 0  # model initialisation, data order, quantiser restarts
    num_workers: int = 0  # DataLoader worker processes (0: load in the training process, best on 2 cores)
    threads: int = 0  # torch intra-op threads per process; 0 = torch's default
    probe_windows: int = 2000  # at most this many windows per split for the action probe (evenly spaced)
    # ridges the action probe chooses from by leave-episodes-out cross-validation on the training windows
    probe_ridges: tuple[float, ...] = RIDGE_GRID
    feature_cache: bool = True  # encode every frame once with the frozen encoder (dataset/features/...)

    def __post_init__(self) -> None:
        for name in ("val_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise LamConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("val_batches", "keep_checkpoints", "num_workers", "threads", "probe_windows"):
            if getattr(self, name) < 0:
                raise LamConfigError(f"train.{name} must be >= 0, got {getattr(self, name)}")
        if not self.probe_ridges or min(self.probe_ridges) <= 0:
            raise LamConfigError(f"train.probe_ridges must be a non-empty list of ridges > 0, got {self.probe_ridges}")


# ---------------------------------------------------------------------------------------------- configuration


def _parse_set(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise LamConfigError(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. lam.future=1 or train.val_every=50")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    if parts[0] not in ("lam", "train") or len(parts) < 2 or not all(parts):
        raise LamConfigError(f"--set {item!r}: the key must start with 'lam.' or 'train.' (e.g. lam.future=1)")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise LamConfigError(f"--set {item!r}: value is not valid YAML: {exc}") from None
    return parts, value


def _nested_set(data: dict[str, Any], keys: list[str], value: Any) -> None:
    for key in keys[:-1]:
        data = data.setdefault(key, {})
        if not isinstance(data, dict):
            raise LamConfigError(f"--set: {'.'.join(keys)}: {key} is not a section")
    data[keys[-1]] = value


def resolve_run_config(config: str | Path, sets: Sequence[str] = (), ablations: Sequence[str] = (),
                       steps: int | None = None) -> tuple[LamConfig, TrainConfig]:
    """(LamConfig, TrainConfig) from a preset name or YAML file, ablations, `--set` overrides and a step count."""
    name = str(config)
    if name in PRESETS:
        preset, lam_over, train_over = name, {}, {}
    else:
        path = Path(name)
        if not path.is_file():
            raise LamConfigError(f"--config {name!r}: neither a preset ({', '.join(PRESETS)}) nor a YAML file")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise LamConfigError(f"{path}: cannot read the run configuration: {exc}") from None
        if not isinstance(data, dict) or set(data) - {"preset", "lam", "train"}:
            raise LamConfigError(f"{path}: expected a mapping with keys preset, lam, train; got "
                                 f"{sorted(data) if isinstance(data, dict) else type(data).__name__}")
        preset, lam_over, train_over = data.get("preset", "paper"), dict(data.get("lam") or {}), dict(
            data.get("train") or {})
    for ablation in ablations:
        if ablation not in ABLATIONS:
            raise LamConfigError(f"unknown ablation {ablation!r}; known: {', '.join(ABLATIONS)}")
        lam_over.update(ABLATIONS[ablation])
    for item in sets:
        keys, value = _parse_set(item)
        _nested_set(lam_over if keys[0] == "lam" else train_over, keys[1:], value)
    if steps is not None:
        _nested_set(lam_over, ["optim", "total_steps"], int(steps))
    try:
        lam = lam_preset(preset, lam_over)
        train = from_mapping(TrainConfig, train_over, where="train")
    except ConfigError as exc:
        raise LamConfigError(str(exc)) from None
    return lam, train


def run_config_mapping(lam: LamConfig, train: TrainConfig) -> dict[str, Any]:
    return {"lam": to_mapping(lam), "train": to_mapping(train)}


# ---------------------------------------------------------------------------------------------- data


def window_spec(config: LamConfig):
    from ssm_vla.data.windows import WindowSpec

    # history 1: the LAM reads only the current frame; chunk N*K: the actions that lead from s_t to s_{t+NK}
    # (the action probe's target).
    return WindowSpec(history=1, future=config.future, stride=config.stride, chunk=config.future * config.stride)


def feature_cache(dataset, module: LamModule, progress: bool = True, build: bool = True):
    """The FeatureCache of this LAM's frozen encoder at its image size (built if missing and `build`)."""
    from ssm_vla.data.features import FeatureCache

    cfg = module.config
    key_config = {"image_encoder": to_mapping(cfg.image_encoder), "image_size": cfg.image_size,
                  "resize": "bilinear-antialias"}  # what frames_from_batch does to the frames
    cache = FeatureCache(dataset, cfg.image_encoder.name, key_config)
    if build and not cache.complete():
        def encode(images: torch.Tensor) -> torch.Tensor:
            x = _resize(images.float() / 255.0, cfg.image_size, cfg, f"{dataset.root} frames", depth=False)
            return module.encode_frames(x[:, None])[:, 0]

        cache.build(encode, batch_size=64, progress=progress)
    return cache


def dataset_with_features(module: LamModule, data: str | Path, progress: bool = True):
    """(Dataset at `data`, this LAM's FeatureCache on it, built if missing) for a trained LAM's checks; LamRunError
    if the dataset cannot be read or lacks a camera the LAM reads."""
    from ssm_vla.data.dataset import Dataset, DatasetError

    try:
        dataset = Dataset(data)
    except DatasetError as exc:
        raise LamRunError(str(exc)) from None
    missing = [c for c in module.config.cameras if c not in dataset.cameras]
    if missing:
        raise LamRunError(f"{dataset.root}: the LAM reads camera(s) {missing}; the dataset has {dataset.cameras}")
    return dataset, feature_cache(dataset, module, progress=progress)


def open_windows(dataset, config: LamConfig, split: str | None, cache=None, successful_only: bool = True):
    from ssm_vla.data.windows import WindowDataset

    return WindowDataset(dataset, window_spec(config), split=split, cameras=list(config.cameras),
                         successful_only=successful_only, features=cache)


class StepBatches(torch.utils.data.Sampler):
    """Batches of window indices for optimiser steps start..total-1 of one rank.

    Epoch e is a permutation seeded by seed + e; step j of an epoch takes the j-th global batch of it and rank r
    its r-th slice. A step's batch depends only on (seed, step), so a resumed run reads exactly the batches a
    straight run would (DistributedSampler has no way to start mid-epoch).
    """

    def __init__(self, size: int, batch: int, world: int, rank: int, seed: int, start: int, total: int) -> None:
        self.size, self.batch, self.world, self.rank = size, batch, world, rank
        self.seed, self.start, self.total = seed, start, total
        self.per_epoch = size // (batch * world)
        if self.per_epoch < 1:
            raise LamConfigError(f"{size} training windows are fewer than one global batch of {batch * world} "
                                 "(lam.optim.batch_size): lower the batch size or add episodes")

    def __len__(self) -> int:
        return max(0, self.total - self.start)

    def __iter__(self) -> Iterator[list[int]]:
        epoch, order = None, None
        for step in range(self.start, self.total):
            if step // self.per_epoch != epoch:
                epoch = step // self.per_epoch
                order = torch.randperm(self.size, generator=torch.Generator().manual_seed(self.seed + epoch))
            first = (step % self.per_epoch) * self.batch * self.world + self.rank * self.batch
            yield order[first:first + self.batch].tolist()


def spread(count: int, limit: int) -> list[int]:
    """`limit` indices spread evenly over range(count) (all of them if limit is 0 or count <= limit)."""
    if limit <= 0 or count <= limit:
        return list(range(count))
    return sorted({int(i) for i in np.linspace(0, count - 1, limit).round()})


def _loader(windows, indices: list[int], batch: int, workers: int) -> torch.utils.data.DataLoader:
    subset = torch.utils.data.Subset(windows, indices)
    # Its own generator: creating a loader must not draw from the global RNG (resume reproducibility).
    return torch.utils.data.DataLoader(subset, batch_size=batch, shuffle=False, num_workers=workers,
                                       generator=torch.Generator().manual_seed(0))


# ---------------------------------------------------------------------------------------------- distributed


@dataclass
class Dist:
    world: int = 1
    rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            torch.distributed.barrier()

    def any(self, flag: bool) -> bool:
        """True on every rank if `flag` is True on any rank."""
        if self.world == 1:
            return flag
        value = torch.tensor([1.0 if flag else 0.0], device=self.device)
        torch.distributed.all_reduce(value, op=torch.distributed.ReduceOp.MAX)
        return bool(value.item() > 0)


def init_distributed(device: str | None = None) -> Dist:
    """torch.distributed from torchrun's environment (WORLD_SIZE, RANK, LOCAL_RANK); a single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() if device is None else device.startswith("cuda")
    if world > 1:
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if cuda else "gloo")
        rank = torch.distributed.get_rank()
    else:
        rank = 0
    if cuda:
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device(device or "cpu")
    return Dist(world, rank, dev)


# ---------------------------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate(module: LamModule, loader) -> dict[str, float]:
    """Validation figures over a loader: batch-weighted means; perplexity and codes used over all tokens."""
    was_training = module.training
    module.eval()
    sums: dict[str, float] = {}
    count = 0
    codes = torch.zeros(module.config.quantizer.codebook_size, dtype=torch.float64)
    for batch in loader:
        step = module(batch)
        n = step.frames.current_rgb.shape[0]
        for key, value in step.metrics.items():
            if key not in ("codebook_perplexity", "codes_used", "codes_restarted", "tokens_per_frame"):
                sums[key] = sums.get(key, 0.0) + float(value) * n
        codes += torch.bincount(step.output.indices.flatten().cpu(), minlength=codes.numel()).double()
        count += n
    module.train(was_training)
    if not count:
        raise LamRunError("no validation windows to evaluate")
    out = {k: v / count for k, v in sums.items()}
    probs = codes / codes.sum()
    out["codebook_perplexity"] = float(torch.exp(-(probs * probs.clamp_min(1e-12).log()).sum()))
    out["codes_used"] = int((codes > 0).sum())
    out["windows"] = count
    return out


@torch.no_grad()
def encode_tokens(module: LamModule, loader) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(tokens (M, cams, N, T) int64, actions (M, A, D), episodes (M,)) of every window of a loader, in order."""
    was_training = module.training
    module.eval()
    tokens, actions, episodes = [], [], []
    device = next(module.model.parameters()).device
    cams = len(module.config.cameras)
    for batch in loader:
        frames = frames_from_batch(batch, module.config)
        features = frames.features
        if features is None:
            features = module.encode_frames(torch.cat([frames.current_rgb[:, None], frames.future_rgb], 1).to(device))
        indices = module.model.encode(features.to(device)).indices.cpu()  # (cams*B, N, T), cameras stacked
        b = indices.shape[0] // cams
        tokens.append(indices.reshape(cams, b, *indices.shape[1:]).transpose(0, 1))
        actions.append(batch["actions"])
        episodes.append(torch.as_tensor(batch["episode"]))
    module.train(was_training)
    return torch.cat(tokens), torch.cat(actions), torch.cat(episodes)


def action_probe(module: LamModule, train_windows, val_windows, config: TrainConfig, batch: int) -> ProbeResult:
    """How much the latent tokens say about the executed actions on held-out episodes (ssm_vla.lam.probe)."""
    cfg = module.config
    x_tr, y_tr, ep_tr = encode_tokens(module, _loader(train_windows, spread(len(train_windows), config.probe_windows),
                                                      batch, config.num_workers))
    x_va, y_va, _ = encode_tokens(module, _loader(val_windows, spread(len(val_windows), config.probe_windows),
                                                  batch, config.num_workers))
    space = get_action_space(train_windows.dataset.index["action_space"])
    return action_probe_from_tokens(x_tr, y_tr, ep_tr, x_va, y_va, cfg.quantizer.codebook_size, space,
                                    cfg.future, cfg.stride, config.probe_ridges)


def probe_checkpoint(ckpt: str | Path, data: str | Path, probe_windows: int = 2000,
                     ridges: Sequence[float] = RIDGE_GRID, batch: int = 64, progress: bool = True,
                     frozen=None) -> ProbeResult:
    """The action probe of a trained LAM on a dataset's train (fit) and val (score) episodes."""
    module, _ = load_lam(ckpt, frozen=frozen)
    dataset, cache = dataset_with_features(module, data, progress)
    train_windows = open_windows(dataset, module.config, "train", cache)
    val_windows = open_windows(dataset, module.config, "val", cache)
    if len(train_windows) < 2 or len(val_windows) < 2:
        raise LamRunError(f"{dataset.root}: the probe needs windows in both splits; it has {len(train_windows)} "
                          f"training and {len(val_windows)} validation windows")
    config = TrainConfig(probe_windows=probe_windows, probe_ridges=tuple(ridges))
    return action_probe(module, train_windows, val_windows, config, batch)


# ---------------------------------------------------------------------------------------------- curves


def read_metrics(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def plot_curves(records: list[dict[str, Any]], out: Path) -> Path:
    """RUN/curves.png: training loss terms (log scale) and validation PSNR against the copy baseline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = [r for r in records if r["split"] == "train"]
    val = [r for r in records if r["split"] == "val"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = [r["step"] for r in train]
    for key in ("loss", "loss_rgb_l2", "loss_lpips", "loss_depth", "loss_commitment"):
        values = [r.get(key) for r in train]
        if any(v is not None for v in values):
            axes[0].plot(steps, values, label=key, lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].set_title("training loss")
    axes[0].legend(fontsize=7)
    vsteps = [r["step"] for r in val]
    axes[1].plot(vsteps, [r["psnr_rgb"] for r in val], "o-", label="reconstruction from z")
    axes[1].plot(vsteps, [r["psnr_rgb_copy"] for r in val], "s--", label="copy current frame")
    if any("psnr_rgb_other_z" in r for r in val):
        axes[1].plot(vsteps, [r.get("psnr_rgb_other_z") for r in val], "x:", label="another window's z")
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("dB")
    axes[1].set_title("validation PSNR (RGB)")
    axes[1].legend(fontsize=7)
    if any("depth_absrel" in r for r in val):
        axes[2].plot(vsteps, [r.get("depth_absrel") for r in val], "o-", label="depth AbsRel")
    axes[2].plot(vsteps, [r["codebook_perplexity"] / max(1, r.get("codebook_size", 32)) for r in val], "^-",
                 label="perplexity / codebook size")
    axes[2].set_xlabel("step")
    axes[2].set_title("validation depth AbsRel, codebook use")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    tmp = out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)
    return out


# ---------------------------------------------------------------------------------------------- training


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Path
    figures: dict[str, Any]


def _rng_state() -> dict[str, torch.Tensor]:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            state[f"cuda.{i}"] = s
    return state


def _set_rng_state(state: Mapping[str, torch.Tensor]) -> None:
    torch.set_rng_state(state["torch"])
    cuda = [state[k] for k in sorted(k for k in state if k.startswith("cuda."))]
    if cuda and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(cuda[:torch.cuda.device_count()])


def _check_run_dir(run_dir: Path, resume: bool) -> None:
    has_checkpoint = (run_dir / LAST).exists() or (run_dir / CHECKPOINTS).is_dir()
    if resume and not has_checkpoint:
        raise LamRunError(f"{run_dir}: nothing to resume (no '{LAST}' checkpoint)")
    if not resume and run_dir.exists() and any(run_dir.iterdir()):
        raise LamRunError(f"{run_dir}: already exists and is not empty; pass --resume to continue its last "
                          "checkpoint, or choose another --out")


def train_lam(lam: LamConfig | None, train: TrainConfig | None, data: str | Path, run_dir: str | Path,
              resume: bool = False, until: int | None = None, progress: bool = True,
              frozen: tuple[torch.nn.Module, torch.nn.Module] | None = None, device: str | None = None) -> TrainResult:
    """Train (or resume) a LAM run; returns the checkpoint and the figures (see docs/LAM.md "Training").

    lam/train None with resume: the checkpoint's own config. `until`: stop after that step (checkpoint written),
    to be resumed later. `frozen`: (image encoder, LPIPS) to reuse instead of building them (tests).
    """
    from ssm_vla.data.dataset import Dataset, DatasetError

    run_dir = Path(run_dir)
    _check_run_dir(run_dir, resume)
    checkpoint = open_checkpoint(run_dir) if resume else None
    if checkpoint is not None:
        saved_lam = lam_config_from_mapping(checkpoint.config["lam"], where=f"{checkpoint.path} config")
        lam = lam or saved_lam
        train = train or from_mapping(TrainConfig, checkpoint.config.get("train", {}), where="checkpoint train")
    if lam is None or train is None:
        raise LamConfigError("train_lam: a LamConfig and a TrainConfig are needed unless resuming")
    dist = init_distributed(device)
    dist.barrier()  # every rank has checked the run directory before rank 0 writes into it
    if train.threads:
        torch.set_num_threads(train.threads)
    total = lam.optim.total_steps
    stop = min(total, until) if until is not None else total
    if lam.optim.batch_size % dist.world:
        raise LamConfigError(f"lam.optim.batch_size {lam.optim.batch_size} is not divisible by the "
                             f"{dist.world} processes (it is the global batch)")
    batch = lam.optim.batch_size // dist.world
    try:
        dataset = Dataset(data)
    except DatasetError as exc:
        raise LamRunError(str(exc)) from None

    torch.manual_seed(train.seed)
    if frozen is not None:
        module = LamModule(lam, image_encoder=frozen[0], lpips=frozen[1])
    else:
        module = LamModule(lam)
    module.to(dist.device)
    cache = None
    if train.feature_cache:
        if dist.main:
            cache = feature_cache(dataset, module, progress=progress)
        dist.barrier()
        cache = cache or feature_cache(dataset, module, build=False)
    try:
        train_windows = open_windows(dataset, lam, "train", cache)
        val_windows = open_windows(dataset, lam, "val", cache)
    except DatasetError as exc:
        raise LamRunError(str(exc)) from None
    if not len(val_windows):
        raise LamRunError(f"{dataset.root}: no validation windows (val episodes with more than "
                          f"{lam.future * lam.stride} steps); the figures need held-out episodes")

    optimizer = build_optimizer(module, lam.optim)
    scheduler = build_scheduler(optimizer, lam.optim)
    named = [(n, p) for n, p in module.named_parameters() if p.requires_grad]
    param_names, params = [n for n, _ in named], [p for _, p in named]
    start = 0
    if checkpoint is not None:
        where = str(checkpoint.path)
        module.model.load_checkpoint_state(checkpoint.model_state(), saved_config=checkpoint.config["lam"],
                                           where=where)
        optimizer.load_state_dict(checkpoint.optimizer_state(param_names, params))
        scheduler.load_state_dict(checkpoint.trainer["scheduler"])
        _set_rng_state(checkpoint.rng_state())
        start = checkpoint.step
    net: torch.nn.Module = module
    if dist.world > 1:
        import inspect

        ddp = torch.nn.parallel.DistributedDataParallel
        # Buffers are synced once at construction (same initial codebook), not before every forward: the
        # quantiser keeps the codebooks equal with its own all-reduce of the EMA statistics.
        no_forward_sync = ({"forward_sync_buffers": False} if "forward_sync_buffers" in
                           inspect.signature(ddp.__init__).parameters else {"broadcast_buffers": False})
        net = ddp(module, device_ids=[dist.device.index] if dist.device.type == "cuda" else None, **no_forward_sync)

    metrics_path = run_dir / "metrics.jsonl"
    if dist.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        kept = [r for r in read_metrics(metrics_path) if r["step"] <= start]  # drop steps after the checkpoint
        metrics_path.write_text("".join(json.dumps(r) + "\n" for r in kept), encoding="utf-8")
    val_loader = _loader(val_windows, spread(len(val_windows), train.val_batches * batch), batch, train.num_workers)
    sampler = StepBatches(len(train_windows), batch, dist.world, dist.rank, train.seed, start, stop)
    loader = torch.utils.data.DataLoader(train_windows, batch_sampler=sampler, num_workers=train.num_workers,
                                         generator=torch.Generator().manual_seed(train.seed))
    config_mapping = run_config_mapping(lam, train)
    last_good = str((run_dir / LAST).resolve()) if (run_dir / LAST).exists() else None

    def save(step: int, val: dict[str, float] | None) -> Path:
        bad = [n for n, t in module.model.state_dict().items() if t.is_floating_point() and not torch.isfinite(t).all()]
        if bad:
            raise LamTrainingError(f"step {step}: non-finite model state ({', '.join(bad[:5])}); no checkpoint "
                                   f"written; last good checkpoint: {last_good or 'none'}")
        tensors, rest = flatten_optimizer_state(optimizer.state_dict(), param_names, params)
        trainer_state = {"step": step, "epoch": step // sampler.per_epoch, "seed": train.seed,
                         "world_size": dist.world, "scheduler": scheduler.state_dict(), "val": val}
        return write_checkpoint(run_dir, step, module.model.state_dict(), tensors, rest, _rng_state(),
                                config_mapping, trainer_state, keep=train.keep_checkpoints)

    def validate(step: int) -> dict[str, float]:
        val = evaluate(module, val_loader)
        val.update(codebook_size=lam.quantizer.codebook_size)
        record = {"split": "val", "step": step, **val}
        with metrics_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(record) + "\n")
        plot_curves(read_metrics(metrics_path), run_dir / "curves.png")
        return val

    module.train()
    bar = tqdm(total=stop, initial=start, desc="train lam", unit="step", disable=not (progress and dist.main),
               mininterval=1.0, dynamic_ncols=True)
    train_time, samples, val = 0.0, 0, None
    step = start
    tick = time.perf_counter()
    try:
        for windows in loader:
            step += 1
            out, failure = None, None
            try:
                out = net(windows)
            except LamLossError as exc:
                failure = str(exc)
            if dist.any(failure is not None):
                raise LamTrainingError(
                    f"step {step}: {failure or 'a non-finite loss on another rank'}; training stopped without "
                    f"writing a checkpoint from this state; last good checkpoint: {last_good or 'none'} "
                    "(continue from it with --resume)")
            optimizer.zero_grad(set_to_none=True)
            out.loss.backward()
            clip = lam.optim.grad_clip_norm
            grad_norm = torch.nn.utils.clip_grad_norm_(params, clip if clip else float("inf"))
            if dist.any(not bool(torch.isfinite(grad_norm))):
                raise LamTrainingError(
                    f"step {step}: non-finite gradient norm ({float(grad_norm)}) with a finite loss "
                    f"({float(out.loss.detach())}); no checkpoint written from this state; last good checkpoint: "
                    f"{last_good or 'none'} (continue from it with --resume)")
            lr = optimizer.param_groups[0]["lr"]
            optimizer.step()
            scheduler.step()
            now = time.perf_counter()
            train_time += now - tick
            samples += batch * dist.world
            if dist.main:
                record = {"split": "train", "step": step, **out.metrics, "lr": lr, "grad_norm": float(grad_norm),
                          "samples_per_s": samples / max(train_time, 1e-9)}
                with metrics_path.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(record) + "\n")
                bar.set_postfix(loss=f"{out.metrics['loss']:.4f}", psnr=f"{out.metrics['psnr_rgb']:.1f}",
                                sps=f"{record['samples_per_s']:.1f}", refresh=False)
                bar.update(1)
                final = step == stop
                if step % train.val_every == 0 or final:
                    val = validate(step)
                if step % train.checkpoint_every == 0 or final:
                    last_good = str(save(step, val))
            dist.barrier()
            tick = time.perf_counter()
    finally:
        bar.close()
    if step == start and dist.main:  # nothing left to train (resumed at the end): still report figures
        val = validate(step)
    figures: dict[str, Any] = {}
    if dist.main:
        records = read_metrics(metrics_path)
        train_records = [r for r in records if r["split"] == "train"]
        val = val or evaluate(module, val_loader)
        try:
            probe = action_probe(module, train_windows, val_windows, train, batch).figures()
        except ValueError as exc:  # a split with fewer than 2 windows: nothing to fit or to score
            tqdm.write(f"action probe skipped: {exc}")
            probe = {"action_probe_r2": math.nan}
        last_losses = [r["loss"] for r in train_records[-10:]]
        figures = {
            "loss_first": train_records[0]["loss"] if train_records else None,
            "loss_last": float(np.mean(last_losses)) if last_losses else None,
            "val_psnr_rgb": val["psnr_rgb"],
            "val_psnr_rgb_copy_baseline": val["psnr_rgb_copy"],
            "val_psnr_rgb_other_z": val.get("psnr_rgb_other_z"),
            "val_lpips": val.get("loss_lpips"),
            "val_lpips_copy_baseline": val.get("loss_lpips_copy"),
            "val_depth_absrel": val.get("depth_absrel"),
            "codebook_perplexity": val["codebook_perplexity"],
            "codes_used": val["codes_used"],
            "tokens_per_frame": lam.tokens_per_frame,
            "frames": lam.future,
            "stride": lam.stride,
            "codebook_size": lam.quantizer.codebook_size,
            **probe,
            "samples_per_s": samples / train_time if train_time > 0 else None,
            "steps": step,
            "total_steps": total,
            "world_size": dist.world,
            "train_windows": len(train_windows),
            "val_windows": len(val_windows),
            "val_windows_evaluated": val["windows"],
        }
        for k in range(1, lam.future + 1):
            figures[f"val_psnr_rgb_k{k}"] = val.get(f"psnr_rgb_k{k}")
    dist.barrier()
    final_checkpoint = (run_dir / LAST).resolve()
    return TrainResult(run_dir, final_checkpoint, figures)


def finite_figures(figures: Mapping[str, Any]) -> dict[str, Any]:
    """NaN/Inf floats -> None, so --json stays valid JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in figures.items()}


def load_lam(path: str | Path, requested: LamConfig | None = None, device: str = "cpu",
             frozen: tuple[torch.nn.Module, torch.nn.Module] | None = None) -> tuple[LamModule, Any]:
    """A trained LamModule (eval mode) from a run directory or checkpoint, and the Checkpoint.

    With `requested`, the model is built from it and the checkpoint must match its architecture
    (LamCheckpointError naming each mismatching field); otherwise the checkpoint's own config is used.
    """
    checkpoint = open_checkpoint(path)
    saved = lam_config_from_mapping(checkpoint.config["lam"], where=f"{checkpoint.path}/config.json")
    config = requested or saved
    if frozen is not None:
        module = LamModule(config, image_encoder=frozen[0], lpips=frozen[1])
    else:
        module = LamModule(config)
    module.model.load_checkpoint_state(checkpoint.model_state(), saved_config=saved, where=str(checkpoint.path))
    module.to(device).eval()
    return module, checkpoint


__all__ = [
    "LamTrainingError",
    "TrainConfig",
    "TrainResult",
    "action_probe",
    "dataset_with_features",
    "encode_tokens",
    "evaluate",
    "feature_cache",
    "load_lam",
    "open_windows",
    "probe_checkpoint",
    "plot_curves",
    "resolve_run_config",
    "run_config_mapping",
    "train_lam",
    "window_spec",
]
