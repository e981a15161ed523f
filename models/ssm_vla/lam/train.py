"""Training a Farsighted-LAM on a dataset: the loop, validation, checkpoints, curves and the final figures.

    lam, train = resolve_run_config("tiny", sets=["lam.future=1", "train.val_every=50"], steps=2000)
    result = train_lam(lam, train, data="datasets/A", run_dir="runs/lam-tiny")     # TrainResult
    result.figures["val_psnr_rgb"], result.figures["action_probe_r2"]

Configuration (docs/LAM.md "Training"): a run is a LamConfig (the model, its losses, AdamW and the schedule:
`optim.total_steps` and `optim.batch_size` live there because the cosine schedule reads them) and a TrainConfig
(how the loop runs). `--config` names a preset (`tiny`, `paper`) or a YAML file `{preset: NAME, lam: {...},
train: {...}}`; `--set lam.a.b=VALUE` / `--set train.x=VALUE` override single fields (VALUE parsed as YAML);
`--ablation one_frame|no_depth` applies `ABLATIONS`; `--steps S` sets `lam.optim.total_steps`.

The loop itself (progress, validation, checkpoints, resume, NaN stop, torchrun data parallel) is the shared one,
ssm_vla.training.loop; this module is the LAM's TrainingTask: its data, validation figures, probe and curves.
Under `torchrun --nproc_per_node=K` each rank gets its share of every global batch (`optim.batch_size` is the
global batch); the quantiser all-reduces its EMA statistics (quantizer.py), so the codebooks stay equal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from ssm_vla.action_space import get_action_space
from ssm_vla.config import ConfigError, from_mapping, to_mapping
from ssm_vla.lam.checkpoint import LamRunError, open_checkpoint
from ssm_vla.lam.config import (
    ABLATIONS,
    PRESETS,
    LamConfig,
    LamConfigError,
    LamError,
    lam_config_from_mapping,
    lam_preset,
)
from ssm_vla.lam.module import LamModule, _resize, frames_from_batch
from ssm_vla.lam.probe import RIDGE_GRID, ProbeResult, action_probe_from_tokens
from ssm_vla.training.checkpoint import Checkpoint
from ssm_vla.training.config import TrainConfig as LoopConfig
from ssm_vla.training.data import spread, subset_loader
from ssm_vla.training.distributed import Dist
from ssm_vla.training.errors import TaskErrors, TrainingStopped
from ssm_vla.training.loop import FinalContext, TrainResult, check_run_dir, run_training
from ssm_vla.training.records import finite_figures, pyplot, save_figure
from ssm_vla.training.run_config import resolve_overrides


class LamTrainingError(LamError, TrainingStopped):
    """Training stopped (a NaN/Inf loss or gradient, ...): names the step and the cause, and the last good checkpoint."""


@dataclass(frozen=True)
class TrainConfig(LoopConfig):
    """How the LAM's training loop runs (the model, losses, optimiser, batch size and step count are in LamConfig):
    the shared loop settings plus the action probe's."""

    probe_windows: int = 2000  # at most this many windows per split for the action probe (evenly spaced)
    # ridges the action probe chooses from by leave-episodes-out cross-validation on the training windows
    probe_ridges: tuple[float, ...] = RIDGE_GRID

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ConfigError as exc:
            raise LamConfigError(str(exc)) from None
        if self.probe_windows < 0:
            raise LamConfigError(f"train.probe_windows must be >= 0, got {self.probe_windows}")
        if not self.probe_ridges or min(self.probe_ridges) <= 0:
            raise LamConfigError(f"train.probe_ridges must be a non-empty list of ridges > 0, got {self.probe_ridges}")


ERRORS = TaskErrors(run=LamRunError, stopped=LamTrainingError, config=LamConfigError)


# ---------------------------------------------------------------------------------------------- configuration


def resolve_run_config(config: str | Path, sets: Sequence[str] = (), ablations: Sequence[str] = (),
                       steps: int | None = None) -> tuple[LamConfig, TrainConfig]:
    """(LamConfig, TrainConfig) from a preset name or YAML file, ablations, `--set` overrides and a step count."""
    run = resolve_overrides(config, "lam", tuple(PRESETS), ABLATIONS, sets, ablations, steps, error=LamConfigError)
    try:
        lam = lam_preset(run.preset, run.model)
        train = from_mapping(TrainConfig, run.train, where="train")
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
    train_rows, val_rows = spread(len(train_windows), config.probe_windows), spread(len(val_windows), config.probe_windows)
    x_tr, y_tr, ep_tr = encode_tokens(module, subset_loader(train_windows, train_rows, batch, config.num_workers))
    x_va, y_va, _ = encode_tokens(module, subset_loader(val_windows, val_rows, batch, config.num_workers))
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


def plot_curves(records: list[dict[str, Any]], out: Path) -> Path:
    """RUN/curves.png: training loss terms (log scale) and validation PSNR against the copy baseline."""
    plt = pyplot()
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
    return save_figure(fig, out)


# ---------------------------------------------------------------------------------------------- training


class LamTask:
    """The Farsighted-LAM as a task of the shared training loop (ssm_vla.training.loop)."""

    section = "lam"
    errors = ERRORS
    sync_buffers = False  # the quantiser keeps its codebooks equal across ranks itself

    def __init__(self, lam: LamConfig, train: TrainConfig, data: str | Path,
                 frozen: tuple[torch.nn.Module, torch.nn.Module] | None = None) -> None:
        self.lam, self.train, self.data, self.frozen = lam, train, data, frozen
        self.optim = lam.optim

    def config_mapping(self) -> dict[str, Any]:
        return run_config_mapping(self.lam, self.train)

    def build_module(self, device: torch.device) -> LamModule:
        if self.frozen is not None:
            module = LamModule(self.lam, image_encoder=self.frozen[0], lpips=self.frozen[1])
        else:
            module = LamModule(self.lam)
        return module.to(device)

    def trainable(self, module: LamModule) -> torch.nn.Module:
        return module.model

    def open_data(self, module: LamModule, dist: Dist, progress: bool):
        from ssm_vla.data.dataset import Dataset, DatasetError

        try:
            dataset = Dataset(self.data)
        except DatasetError as exc:
            raise LamRunError(str(exc)) from None
        cache = None
        if self.train.feature_cache:
            if dist.main:
                cache = feature_cache(dataset, module, progress=progress)
            dist.barrier()
            cache = cache or feature_cache(dataset, module, build=False)
        try:
            train_windows = open_windows(dataset, self.lam, "train", cache)
            val_windows = open_windows(dataset, self.lam, "val", cache)
        except DatasetError as exc:
            raise LamRunError(str(exc)) from None
        if not len(val_windows):
            raise LamRunError(f"{dataset.root}: no validation windows (val episodes with more than "
                              f"{self.lam.future * self.lam.stride} steps); the figures need held-out episodes")
        return train_windows, val_windows

    def load_model(self, module: LamModule, checkpoint: Checkpoint) -> None:
        module.model.load_checkpoint_state(checkpoint.model_state(), saved_config=checkpoint.config["lam"],
                                           where=str(checkpoint.path))

    def evaluate(self, module: LamModule, loader) -> dict[str, Any]:
        val = evaluate(module, loader)
        val.update(codebook_size=self.lam.quantizer.codebook_size)
        return val

    def plot_curves(self, records: list[dict[str, Any]], out: Path) -> Path:
        return plot_curves(records, out)

    def postfix(self, metrics: Mapping[str, Any]) -> dict[str, str]:
        return {"loss": f"{metrics['loss']:.4f}", "psnr": f"{metrics['psnr_rgb']:.1f}"}

    def figures(self, module: LamModule, context: FinalContext) -> dict[str, Any]:
        lam, val = self.lam, context.val
        try:
            probe = action_probe(module, context.train_windows, context.val_windows, self.train,
                                 context.batch).figures()
        except ValueError as exc:  # a split with fewer than 2 windows: nothing to fit or to score
            tqdm.write(f"action probe skipped: {exc}")
            probe = {"action_probe_r2": math.nan}
        figures = {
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
            "val_windows_evaluated": val["windows"],
        }
        for k in range(1, lam.future + 1):
            figures[f"val_psnr_rgb_k{k}"] = val.get(f"psnr_rgb_k{k}")
        return figures


def train_lam(lam: LamConfig | None, train: TrainConfig | None, data: str | Path, run_dir: str | Path,
              resume: bool = False, until: int | None = None, progress: bool = True,
              frozen: tuple[torch.nn.Module, torch.nn.Module] | None = None, device: str | None = None) -> TrainResult:
    """Train (or resume) a LAM run; returns the checkpoint and the figures (see docs/LAM.md "Training").

    lam/train None with resume: the checkpoint's own config. `until`: stop after that step (checkpoint written),
    to be resumed later. `frozen`: (image encoder, LPIPS) to reuse instead of building them (tests).
    """
    run_dir = Path(run_dir)
    check_run_dir(run_dir, resume, LamRunError)
    checkpoint = open_checkpoint(run_dir, resumable=True) if resume else None
    if checkpoint is not None:
        saved_lam = lam_config_from_mapping(checkpoint.config["lam"], where=f"{checkpoint.path} config")
        lam = lam or saved_lam
        train = train or from_mapping(TrainConfig, checkpoint.config.get("train", {}), where="checkpoint train")
    if lam is None or train is None:
        raise LamConfigError("train_lam: a LamConfig and a TrainConfig are needed unless resuming")
    return run_training(LamTask(lam, train, data, frozen), train, run_dir, checkpoint, until, progress, device)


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
    "LamTask",
    "LamTrainingError",
    "TrainConfig",
    "TrainResult",
    "action_probe",
    "dataset_with_features",
    "encode_tokens",
    "evaluate",
    "feature_cache",
    "finite_figures",
    "load_lam",
    "open_windows",
    "plot_curves",
    "probe_checkpoint",
    "resolve_run_config",
    "run_config_mapping",
    "spread",
    "train_lam",
    "window_spec",
]
