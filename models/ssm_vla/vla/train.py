"""Training an SSM-VLA (or the ACT baseline) on a dataset with a frozen F-LAM's tokens: the VLA's TrainingTask.

    vla, train = resolve_run_config("tiny", sets=["vla.optim.lr=3e-4"], ablations=["no_depth"], steps=3000)
    result = train_vla(vla, train, data="datasets/ABC", lam="runs/lam-tiny", run_dir="runs/vla-tiny")
    result.figures["val_action_mse"], result.figures["val_action_mse_mean_baseline"]

The loop (progress, validation, checkpoints, resume, NaN stop, torchrun data parallel, curves) is the shared one
(ssm_vla.training.loop). A run directory is a training run directory (ssm_vla.training.checkpoint) whose
config.json has "vla", "train" and "deployment" (spec.py) sections. `lam` is an F-LAM run directory: its tokens
of the dataset are exported on the way in, or reused from a previous export of the same checkpoint
(data.ensure_lam_tokens). The figures (docs/VLA.md "Training"):

    val_action_mse                 normalised MSE of the sampled chunk (10 Euler steps, fixed noise) on val rows
    val_action_mse_mean_baseline   the same error of always predicting the training windows' mean chunk
    val_latent_accuracy            argmax accuracy of the plan against the LAM's tokens (val windows with tokens)
    val_latent_accuracy_majority_baseline   always predicting each position's most frequent training token
    val_psnr_next_rgb / _copy_baseline      the VisualCoT frame against copying the current frame
    val_next_depth_absrel          mean |d - d*| / d* of the predicted depth
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ssm_vla.action_space import ActionSpace, column_groups, get_action_space
from ssm_vla.config import ConfigError, from_mapping, to_mapping
from ssm_vla.training.checkpoint import Checkpoint
from ssm_vla.training.config import TrainConfig
from ssm_vla.training.data import spread
from ssm_vla.training.distributed import Dist
from ssm_vla.training.errors import TaskErrors, TrainingStopped
from ssm_vla.training.loop import FinalContext, TrainResult, check_run_dir, run_training
from ssm_vla.training.records import finite_figures, pyplot, save_figure
from ssm_vla.training.run_config import resolve_overrides
from ssm_vla.vla.checkpoint import VlaRunError, open_checkpoint
from ssm_vla.vla.config import (
    ABLATIONS,
    PRESETS,
    VlaConfig,
    VlaConfigError,
    VlaError,
    vla_config_from_mapping,
    vla_preset,
)
from ssm_vla.vla.data import (
    LamTokens,
    VlaDataError,
    VlaWindows,
    check_depth,
    check_lam_shape,
    lam_shape,
    read_lam,
    dataset_instructions,
    embed_instructions,
    ensure_lam_tokens,
    feature_cache,
    state_sha256,
)
from ssm_vla.vla.model import STD_FLOOR, NormStats, Normalizer, trainable_parameters
from ssm_vla.lam.metrics import psnr_of_mse
from ssm_vla.vla.module import VlaModule, frame_errors
from ssm_vla.vla.spec import DeploymentSpec

BASELINE_WINDOWS = 5000  # training windows the mean-chunk and majority-token baselines are computed from


class VlaTrainingError(VlaError, TrainingStopped):
    """Training stopped (a NaN/Inf loss or gradient): names the step, the cause and the last good checkpoint."""


ERRORS = TaskErrors(run=VlaRunError, stopped=VlaTrainingError, config=VlaConfigError)


def resolve_run_config(config: str | Path, sets: Sequence[str] = (), ablations: Sequence[str] = (),
                       steps: int | None = None) -> tuple[VlaConfig, TrainConfig]:
    """(VlaConfig, TrainConfig) from a preset name or YAML file, ablations, `--set` overrides and a step count."""
    run = resolve_overrides(config, "vla", tuple(PRESETS), ABLATIONS, sets, ablations, steps, default_preset="tiny",
                            error=VlaConfigError)
    try:
        return vla_preset(run.preset, run.model), from_mapping(TrainConfig, run.train, where="train")
    except ConfigError as exc:
        raise VlaConfigError(str(exc)) from None


def model_stats(dataset_stats: NormStats, config: VlaConfig, space: ActionSpace) -> NormStats:
    """The normalisation a model of `config` trains and runs with: the dataset's, with the action columns scaled
    per group (column_groups) when action.normalization is "per_group"."""
    if config.action.normalization == "per_group":
        return dataset_stats.with_group_action_std(column_groups(space).values())
    return dataset_stats


@dataclass
class Baselines:
    """What a policy must beat offline, from the training windows."""

    mean_chunk: torch.Tensor  # (A, D) normalised: the mean chunk
    majority_tokens: torch.Tensor | None  # (N, T): each position's most frequent token
    # The normalisation every chunk figure is reported in: the dataset's per-column mean/std, whatever the
    # model's own (action.normalization), so that runs with different scalings are compared in one unit.
    units: Normalizer


def baselines(windows: VlaWindows, stats: NormStats, limit: int = BASELINE_WINDOWS) -> Baselines:
    """The baselines from the training windows, normalised by `stats`, the units the figures are reported in."""
    rows = spread(len(windows), limit)
    cfg = windows.config
    mean, std = np.asarray(stats.action_mean), np.maximum(np.asarray(stats.action_std), STD_FLOOR)
    total = np.zeros((cfg.action.horizon, len(mean)))
    count = np.zeros((cfg.action.horizon, 1))
    counts = None
    if cfg.uses_latent:
        z = cfg.latent
        counts = torch.zeros(z.future, z.tokens_per_frame, z.codebook_size)
    for i in rows:
        actions, valid = windows.chunk(i)
        total[valid] += (actions[valid] - mean) / std
        count[valid] += 1
        if counts is not None:
            episode, t = windows.index[i]
            tokens = windows.tokens.at(episode, t)
            if tokens is not None:
                counts.scatter_add_(-1, tokens[..., None], torch.ones(*tokens.shape, 1))
    majority = counts.argmax(-1) if counts is not None else None
    return Baselines(torch.from_numpy(total / np.maximum(count, 1)).float(), majority, Normalizer(stats))


@torch.no_grad()
def evaluate(module: VlaModule, loader, reference: Baselines, space_name: str, seed: int = 0,
             motion_quartiles: bool = False) -> dict[str, Any]:
    """Validation figures: batch losses, sampled-chunk error against the mean chunk, plan accuracy against the
    majority token, VisualCoT PSNR against copying. Noise and flow times come from a forked RNG seeded with
    `seed`, so the figures are deterministic and the training RNG is left as it was. `motion_quartiles`: also
    the VisualCoT figures per quartile of scene motion (`motion_quartile_figures`)."""
    was_training = module.training
    module.eval()
    cfg = module.config
    space = get_action_space(space_name)
    groups = {**column_groups(space), **{label: [i] for i, label in enumerate(space.labels)}}
    sums: dict[str, float] = {}
    weights: dict[str, float] = {}

    def add(key: str, value: float, weight: float) -> None:
        if weight > 0 and math.isfinite(value):
            sums[key] = sums.get(key, 0.0) + value * weight
            weights[key] = weights.get(key, 0.0) + weight

    def add_chunk_error(key: str, squared: torch.Tensor, valid: torch.Tensor, rows: float) -> None:
        """`key` over every column of the valid rows, and `key_<name>` for each group and column."""
        add(key, float((squared.mean(-1) * valid).sum()) / max(rows, 1), rows)
        for name, cols in groups.items():
            add(f"{key}_{name}", float((squared[..., cols].mean(-1) * valid).sum()) / max(rows, 1), rows)

    windows = 0
    frame_mse: list[torch.Tensor] = []  # per window: (predicted, copied) squared error of the VisualCoT frame
    normalizer = module.model.normalizer
    units = reference.units.to(normalizer.action_std.device)

    def in_reference_units(chunk: torch.Tensor) -> torch.Tensor:
        return units.actions(normalizer.denormalize_actions(chunk))

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for batch in loader:
            step = module(batch)
            x = step.inputs
            b = x.actions.shape[0]
            windows += b
            for key, value in step.metrics.items():
                if key.startswith(("loss", "psnr", "mse_next")) or key == "next_depth_absrel":
                    add(key, value, b)
            if motion_quartiles and step.frame is not None:
                frame_mse.append(frame_errors(step.frame, x))
            noise = torch.randn_like(x.actions)
            chunk = in_reference_units(module.model.sample_actions(step.states, noise))
            target = in_reference_units(x.actions)
            valid = x.action_valid.float()
            rows = float(valid.sum())
            add_chunk_error("action_mse", (chunk - target).pow(2), valid, rows)
            add_chunk_error("action_mse_mean_baseline",
                            (reference.mean_chunk.to(x.actions.device)[None] - target).pow(2), valid, rows)
            if cfg.action.head == "flow":  # the sampler from the noise's mean: the flow's central chunk
                central = in_reference_units(module.model.sample_actions(step.states, torch.zeros_like(noise)))
                add_chunk_error("action_mse_zero_noise", (central - target).pow(2), valid, rows)
            if step.latent_logits is not None:
                lv = x.latent_valid.float()
                n = float(lv.sum())
                hits = (step.latent_logits.argmax(-1) == x.tokens).float().mean((1, 2))
                add("latent_accuracy", float((hits * lv).sum()) / max(n, 1), n)
                major = (reference.majority_tokens.to(x.tokens.device)[None] == x.tokens).float().mean((1, 2))
                add("latent_accuracy_majority_baseline", float((major * lv).sum()) / max(n, 1), n)
    module.train(was_training)
    if not windows:
        raise VlaRunError("no validation windows to evaluate")
    out: dict[str, Any] = {k: sums[k] / weights[k] for k in sums}
    # PSNR of the mean squared error over all windows: per-window PSNR (psnr_next_rgb, the LAM's convention)
    # weighs a nearly static window, where copying is almost exact, as much as one where the arm moves.
    for key in ("", "_copy"):
        if f"mse_next_rgb{key}" in out:
            out[f"psnr_next_rgb_dataset{key}"] = 10.0 * math.log10(1.0 / max(out[f"mse_next_rgb{key}"], 1e-10))
    if frame_mse:
        out.update(motion_quartile_figures(torch.cat(frame_mse)))
    out["windows"] = windows
    return out


def motion_quartile_figures(frame_mse: torch.Tensor) -> dict[str, float]:
    """VisualCoT PSNR against copying per quartile of the copy error (q1: the stillest windows, where copying
    is almost exact; q4: the arm moving most), and the share of windows where the frame beats copying.
    `frame_mse`: (windows, 2), each window's predicted and copied squared error."""
    predicted, copied = frame_mse[:, 0], frame_mse[:, 1]
    out = {"psnr_next_rgb_beats_copy_fraction": float((predicted < copied).float().mean())}
    order = torch.argsort(copied)
    for q, rows in enumerate(torch.tensor_split(order, 4), start=1):
        if len(rows):
            out[f"psnr_next_rgb_motion_q{q}"] = float(psnr_of_mse(predicted[rows]).mean())
            out[f"psnr_next_rgb_copy_motion_q{q}"] = float(psnr_of_mse(copied[rows]).mean())
    return out


def plot_curves(records: list[dict[str, Any]], out: Path) -> Path:
    """RUN/curves.png: training loss terms, validation action error against the mean chunk, plan accuracy
    against the majority token, VisualCoT PSNR against copying."""
    plt = pyplot()
    train = [r for r in records if r["split"] == "train"]
    val = [r for r in records if r["split"] == "val"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.6))
    steps = [r["step"] for r in train]
    for key in ("loss", "loss_action", "loss_latent", "loss_vision"):
        values = [r.get(key) for r in train]
        if any(v is not None for v in values):
            axes[0].plot(steps, values, label=key, lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_title("training loss")
    axes[0].legend(fontsize=7)
    vsteps = [r["step"] for r in val]
    panels = [(1, "action_mse", "action_mse_mean_baseline", "validation action MSE (normalised)", "sampled chunk",
               "mean chunk"),
              (2, "latent_accuracy", "latent_accuracy_majority_baseline", "validation plan accuracy", "VLA",
               "majority token"),
              (3, "psnr_next_rgb", "psnr_next_rgb_copy", "validation VisualCoT PSNR (dB)", "predicted frame",
               "copy current frame")]
    for index, key, base, title, label, base_label in panels:
        if any(key in r for r in val):
            axes[index].plot(vsteps, [r.get(key) for r in val], "o-", label=label)
            axes[index].plot(vsteps, [r.get(base) for r in val], "s--", label=base_label)
            axes[index].legend(fontsize=7)
        axes[index].set_title(title)
    if any("psnr_next_rgb_dataset" in r for r in val):
        axes[3].plot(vsteps, [r.get("psnr_next_rgb_dataset") for r in val], "x:", label="predicted, of the mean MSE")
        axes[3].plot(vsteps, [r.get("psnr_next_rgb_dataset_copy") for r in val], "+:", label="copy, of the mean MSE")
        axes[3].legend(fontsize=7)
    for ax in axes:
        ax.set_xlabel("step")
    fig.tight_layout()
    return save_figure(fig, out)


class VlaTask:
    """The SSM-VLA (or its ACT baseline) as a task of the shared training loop."""

    section = "vla"
    errors = ERRORS
    sync_buffers = True

    def __init__(self, vla: VlaConfig, train: TrainConfig, data: str | Path, lam: str | Path | None,
                 lpips: torch.nn.Module | None = None, encoders: tuple | None = None) -> None:
        from ssm_vla.data.dataset import Dataset, DatasetError

        self.vla, self.train, self.lam_run = vla, train, lam
        self.optim = vla.optim
        self.lpips, self.encoders = lpips, encoders
        try:
            self.dataset = Dataset(data)
        except DatasetError as exc:
            raise VlaRunError(str(exc)) from None
        index = self.dataset.index
        self.space = get_action_space(index["action_space"])
        # The dataset's per-column statistics are the unit of every reported figure; the model's own may group them.
        self.dataset_stats = NormStats.from_dataset_stats(index["stats"])
        self.stats = model_stats(self.dataset_stats, vla, self.space)
        if vla.uses_latent and lam is None:
            raise VlaConfigError("latent.enabled is on: give the F-LAM run whose tokens the plan predicts (--lam), "
                                 "or train the no_lam ablation")
        self.deployment: DeploymentSpec | None = None
        self.reference: Baselines | None = None

    def config_mapping(self) -> dict[str, Any]:
        return {"vla": to_mapping(self.vla), "train": to_mapping(self.train), "deployment": self.deployment.mapping()}

    def build_module(self, device: torch.device) -> VlaModule:
        return VlaModule(self.vla, self.stats, self.space.dim, lpips=self.lpips).to(device)

    def trainable(self, module: VlaModule) -> torch.nn.Module:
        return module.model

    def frozen_encoders(self):
        """(image encoder, language encoder): given (tests) or built from the config."""
        if self.encoders is not None:
            return self.encoders
        from ssm_vla.vla.policy import build_frozen_encoders

        return build_frozen_encoders(self.vla)

    def open_data(self, module: VlaModule, dist: Dist, progress: bool):
        from ssm_vla.data.dataset import DatasetError

        dataset, cfg = self.dataset, self.vla
        where = str(dataset.root / "dataset.json")
        # Every check that can refuse the run comes before anything is built or exported.
        missing = [c for c in cfg.inputs.cameras if c not in dataset.cameras]
        if missing:
            raise VlaDataError(f"{where}: the VLA reads camera(s) {missing}; the dataset has {dataset.cameras}")
        check_depth(dataset, cfg)
        if cfg.uses_latent:
            check_lam_shape(cfg, lam_shape(read_lam(self.lam_run)[1]), f"--lam {self.lam_run}")
        image_encoder, language_encoder = self.frozen_encoders()
        language = embed_instructions(language_encoder, dataset_instructions(dataset), where)
        if dist.main:
            feature_cache(dataset, cfg, image_encoder, progress)
        dist.barrier()
        cache = feature_cache(dataset, cfg, None, build=False)
        tokens, lam = None, None
        if cfg.uses_latent:
            if dist.main:
                ensure_lam_tokens(self.lam_run, dataset, progress)
            dist.barrier()
            path, lam = ensure_lam_tokens(self.lam_run, dataset, progress=False)
            tokens = LamTokens(path, dataset)
            tokens.check(cfg, f"--lam {self.lam_run}")
        try:
            train_windows = VlaWindows(dataset, cfg, "train", cache, language, tokens)
            val_windows = VlaWindows(dataset, cfg, "val", cache, language, tokens)
        except DatasetError as exc:
            raise VlaRunError(str(exc)) from None
        if not len(val_windows):
            raise VlaRunError(f"{dataset.root}: no validation windows (no successful val episode); the figures need "
                              "held-out episodes")
        self.reference = baselines(train_windows, self.dataset_stats)
        index = dataset.index
        v = cfg.vision
        self.deployment = DeploymentSpec(
            cameras=tuple(cfg.inputs.cameras),
            camera_size={c: tuple(index["cameras"][c]) for c in cfg.inputs.cameras},
            image_size=cfg.inputs.image_size, image_encoder=cfg.inputs.image_encoder.name,
            image_encoder_sha256=state_sha256(image_encoder), language_encoder=cfg.inputs.language_encoder,
            history=cfg.inputs.history, action_space=self.space.name, action_dim=self.space.dim,
            horizon=cfg.action.horizon, control_period_s=float(index["control_period_s"]), normalization=self.stats,
            vision_camera=v.camera if cfg.uses_vision else "", vision_size=v.size if cfg.uses_vision else 0,
            vision_offset=v.offset if cfg.uses_vision else 0, lam=lam, dataset=str(dataset.root),
            action_labels=tuple(self.space.labels))
        return train_windows, val_windows

    def load_model(self, module: VlaModule, checkpoint: Checkpoint) -> None:
        saved = vla_config_from_mapping(checkpoint.config["vla"], where=f"{checkpoint.path}/config.json")
        module.model.load_checkpoint_state(checkpoint.model_state(), saved_config=saved, where=str(checkpoint.path))

    def evaluate(self, module: VlaModule, loader) -> dict[str, Any]:
        return evaluate(module, loader, self.reference, self.space.name)

    def plot_curves(self, records: list[dict[str, Any]], out: Path) -> Path:
        return plot_curves(records, out)

    def postfix(self, metrics: Mapping[str, Any]) -> dict[str, str]:
        out = {"loss": f"{metrics['loss']:.4f}", "act": f"{metrics['loss_action']:.4f}"}
        if "latent_accuracy" in metrics and math.isfinite(metrics["latent_accuracy"]):
            out["z_acc"] = f"{metrics['latent_accuracy']:.2f}"
        return out

    def figures(self, module: VlaModule, context: FinalContext) -> dict[str, Any]:
        val = context.val
        figures = {
            "val_action_mse": val.get("action_mse"),
            "val_action_mse_mean_baseline": val.get("action_mse_mean_baseline"),
            **{f"val_{k}": v for k, v in val.items() if k.startswith("action_mse_") and "baseline" not in k},
            "val_latent_accuracy": val.get("latent_accuracy"),
            "val_latent_accuracy_majority_baseline": val.get("latent_accuracy_majority_baseline"),
            "val_psnr_next_rgb": val.get("psnr_next_rgb"),
            "val_psnr_next_rgb_copy_baseline": val.get("psnr_next_rgb_copy"),
            "val_psnr_next_rgb_dataset": val.get("psnr_next_rgb_dataset"),
            "val_psnr_next_rgb_dataset_copy_baseline": val.get("psnr_next_rgb_dataset_copy"),
            "val_next_depth_absrel": val.get("next_depth_absrel"),
            "val_loss": val.get("loss"),
            "params_trainable": trainable_parameters(module.model),
            "val_windows_evaluated": val.get("windows"),
            "kind": self.vla.kind,
            "attention": self.vla.attention,
        }
        return figures


def validate_checkpoint(ckpt: str | Path, data: str | Path, windows: int = 0, split: str = "val",
                        lam: str | Path | None = None, progress: bool = True, batch: int = 32,
                        encoders: tuple | None = None, lpips: torch.nn.Module | None = None) -> dict[str, Any]:
    """The validation figures of a trained run on a dataset split: all windows (or `windows` spread evenly), the
    baselines from that dataset's training split, deterministic like the figures training reports."""
    from ssm_vla.training.data import subset_loader
    from ssm_vla.vla.policy import load_vla

    model, spec, checkpoint = load_vla(ckpt)
    config = model.config
    train_config = from_mapping(TrainConfig, checkpoint.config.get("train", {}), where=f"{checkpoint.path} train")
    lam = lam if lam is not None else (spec.lam or {}).get("run")
    task = VlaTask(config, train_config, data, lam, lpips=lpips, encoders=encoders)
    module = task.build_module(torch.device("cpu"))
    module.model = model
    train_windows, val_windows = task.open_data(module, Dist(), progress)
    chosen = val_windows if split == "val" else train_windows
    rows = spread(len(chosen), windows)
    figures = evaluate(module, subset_loader(chosen, rows, batch), task.reference, task.space.name,
                       motion_quartiles=True)
    return {"checkpoint": str(checkpoint.path), "step": checkpoint.step, "data": str(data), "split": split,
            "windows": figures.pop("windows"), **{f"{split}_{k}": v for k, v in figures.items()}}


def train_vla(vla: VlaConfig | None, train: TrainConfig | None, data: str | Path, run_dir: str | Path,
              lam: str | Path | None = None, resume: bool = False, until: int | None = None, progress: bool = True,
              device: str | None = None, lpips: torch.nn.Module | None = None,
              encoders: tuple | None = None) -> TrainResult:
    """Train (or resume) a VLA run. With resume, vla/train/lam None take the checkpoint's own. `lpips`/`encoders`:
    frozen parts to reuse instead of building them (tests)."""
    run_dir = Path(run_dir)
    check_run_dir(run_dir, resume, VlaRunError)
    checkpoint = open_checkpoint(run_dir, resumable=True) if resume else None
    if checkpoint is not None:
        vla = vla or vla_config_from_mapping(checkpoint.config["vla"], where=f"{checkpoint.path} config")
        try:
            train = train or from_mapping(TrainConfig, checkpoint.config.get("train", {}), where="checkpoint train")
        except ConfigError as exc:
            raise VlaConfigError(str(exc)) from None
        recorded = (checkpoint.config["deployment"].get("lam") or {}).get("run")
        lam = lam if lam is not None else recorded
    if vla is None or train is None:
        raise VlaConfigError("train_vla: a VlaConfig and a TrainConfig are needed unless resuming")
    task = VlaTask(vla, train, data, lam, lpips=lpips, encoders=encoders)
    return run_training(task, train, run_dir, checkpoint, until, progress, device)


__all__ = ["Baselines", "VlaTask", "VlaTrainingError", "baselines", "evaluate", "finite_figures", "model_stats",
           "plot_curves", "resolve_run_config", "train_vla", "validate_checkpoint"]
