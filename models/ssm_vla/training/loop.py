"""The training loop every model family shares: one process or torchrun data parallel, a progress bar, periodic
validation, atomic resumable checkpoints, bit-exact resume, a NaN stop on every rank, curves and final figures.

A family describes itself as a TrainingTask (ssm_vla.lam.train.LamTask, ssm_vla.vla.train.VlaTask):

    build_module(device)          -> the module to train; its forward(batch) is one step and returns an object with
                                     .loss (a scalar to backpropagate) and .metrics (floats); it raises a LossError
                                     (ssm_vla.training.errors) when a loss term is NaN/Inf
    trainable(module)             -> the nn.Module whose state_dict is the checkpoint's model.safetensors
    open_data(module, dist, progress) -> (train windows, validation windows): map-style datasets
    load_model(module, checkpoint)     restore model weights from a Checkpoint (checking its config)
    evaluate(module, loader)      -> validation figures (floats) over a loader
    plot_curves(records, out)        draw RUN/curves.png from metrics.jsonl's records
    postfix(metrics)              -> the progress bar's few figures
    figures(module, context)      -> the family's final figures (context: FinalContext)

and names its config section (`section`: "lam", "vla"), its optimiser settings (`optim`), its run-config mapping
for config.json (`config_mapping`) and its error classes (`errors`).

Determinism: the model is initialised right after torch.manual_seed(train.seed); each step's batch depends only
on (seed, step) (StepBatches); the RNG state is saved with every checkpoint and restored on resume, so a resumed
run draws exactly what a straight run would. Only rank 0 logs, validates, shows progress and writes checkpoints.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm import tqdm

from ssm_vla.provenance import code_revision
from ssm_vla.training.checkpoint import CHECKPOINTS, LAST, Checkpoint, flatten_optimizer_state, write_checkpoint
from ssm_vla.training.config import TrainConfig
from ssm_vla.training.data import StepBatches, spread, subset_loader
from ssm_vla.training.distributed import Dist, data_parallel, init_distributed
from ssm_vla.training.errors import LossError, RunError, TaskErrors
from ssm_vla.training.optim import OptimConfig, build_optimizer, build_scheduler
from ssm_vla.training.records import append_metrics, read_metrics, truncate_metrics


@dataclass
class FinalContext:
    """What a family's `figures` may use at the end of a run."""

    train_windows: Any
    val_windows: Any
    val: dict[str, Any]  # the last validation figures
    records: list[dict[str, Any]]  # metrics.jsonl
    batch: int  # per-rank batch size
    dist: Dist


class TrainingTask(Protocol):
    section: str
    errors: TaskErrors
    optim: OptimConfig
    sync_buffers: bool

    def config_mapping(self) -> dict[str, Any]: ...
    def build_module(self, device: torch.device) -> torch.nn.Module: ...
    def trainable(self, module: torch.nn.Module) -> torch.nn.Module: ...
    def open_data(self, module: torch.nn.Module, dist: Dist, progress: bool) -> tuple[Any, Any]: ...
    def load_model(self, module: torch.nn.Module, checkpoint: Checkpoint) -> None: ...
    def evaluate(self, module: torch.nn.Module, loader) -> dict[str, Any]: ...
    def plot_curves(self, records: list[dict[str, Any]], out: Path) -> Path: ...
    def postfix(self, metrics: Mapping[str, Any]) -> dict[str, str]: ...
    def figures(self, module: torch.nn.Module, context: FinalContext) -> dict[str, Any]: ...


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Path
    figures: dict[str, Any] = field(default_factory=dict)


def rng_state() -> dict[str, torch.Tensor]:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            state[f"cuda.{i}"] = s
    return state


def set_rng_state(state: Mapping[str, torch.Tensor]) -> None:
    torch.set_rng_state(state["torch"])
    cuda = [state[k] for k in sorted(k for k in state if k.startswith("cuda."))]
    if cuda and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(cuda[:torch.cuda.device_count()])


def check_run_dir(run_dir: Path, resume: bool, error: type[RunError] = RunError) -> None:
    has_checkpoint = (run_dir / LAST).exists() or (run_dir / CHECKPOINTS).is_dir()
    if resume and not has_checkpoint:
        raise error(f"{run_dir}: nothing to resume (no '{LAST}' checkpoint)")
    if not resume and run_dir.exists() and any(run_dir.iterdir()):
        raise error(f"{run_dir}: already exists and is not empty; pass --resume to continue its last "
                    "checkpoint, or choose another --out")


def run_training(task: TrainingTask, train: TrainConfig, run_dir: str | Path, checkpoint: Checkpoint | None = None,
                 until: int | None = None, progress: bool = True, device: str | None = None) -> TrainResult:
    """Train `task` into `run_dir` (continuing `checkpoint` if given; check_run_dir first). `until`: stop after
    that step (a checkpoint is written), to be resumed later."""
    errors = task.errors
    run_dir = Path(run_dir)
    started = time.perf_counter()
    dist = init_distributed(device)
    dist.barrier()  # every rank has checked the run directory before rank 0 writes into it
    if train.threads:
        torch.set_num_threads(train.threads)
    optim = task.optim
    total = optim.total_steps
    stop = min(total, until) if until is not None else total
    if optim.batch_size % dist.world:
        raise errors.config(f"{task.section}.optim.batch_size {optim.batch_size} is not divisible by the "
                            f"{dist.world} processes (it is the global batch)")
    batch = optim.batch_size // dist.world

    torch.manual_seed(train.seed)
    module = task.build_module(dist.device)
    # Preparing data may build frozen encoders or export tokens (random initialisation before weights load), and
    # may or may not happen depending on what earlier runs cached: it must not move the training RNG.
    with torch.random.fork_rng(devices=[]):
        train_windows, val_windows = task.open_data(module, dist, progress)

    optimizer = build_optimizer(module, optim)
    scheduler = build_scheduler(optimizer, optim)
    named = [(n, p) for n, p in module.named_parameters() if p.requires_grad]
    param_names, params = [n for n, _ in named], [p for _, p in named]
    start = 0
    if checkpoint is not None:
        task.load_model(module, checkpoint)
        optimizer.load_state_dict(checkpoint.optimizer_state(param_names, params))
        scheduler.load_state_dict(checkpoint.trainer["scheduler"])
        set_rng_state(checkpoint.rng_state())
        start = checkpoint.step
    net = data_parallel(module, dist, task.sync_buffers)

    metrics_path = run_dir / "metrics.jsonl"
    if dist.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        truncate_metrics(metrics_path, start)
    val_loader = subset_loader(val_windows, spread(len(val_windows), train.val_batches * batch), batch,
                               train.num_workers)
    sampler = StepBatches(len(train_windows), batch, dist.world, dist.rank, train.seed, start, stop,
                          task.section, errors.config)
    loader = torch.utils.data.DataLoader(train_windows, batch_sampler=sampler, num_workers=train.num_workers,
                                         generator=torch.Generator().manual_seed(train.seed))
    config_mapping = task.config_mapping()
    last_good = str((run_dir / LAST).resolve()) if (run_dir / LAST).exists() else None

    def save(step: int, val: dict[str, Any] | None) -> Path:
        state = task.trainable(module).state_dict()
        bad = [n for n, t in state.items() if t.is_floating_point() and not torch.isfinite(t).all()]
        if bad:
            raise errors.stopped(f"step {step}: non-finite model state ({', '.join(bad[:5])}); no checkpoint "
                                 f"written; last good checkpoint: {last_good or 'none'}")
        tensors, rest = flatten_optimizer_state(optimizer.state_dict(), param_names, params)
        trainer_state = {"step": step, "epoch": step // sampler.per_epoch, "seed": train.seed,
                         "world_size": dist.world, "scheduler": scheduler.state_dict(), "val": val,
                         "code": code_revision()}
        return write_checkpoint(run_dir, step, state, tensors, rest, rng_state(), config_mapping, trainer_state,
                                keep=train.keep_checkpoints)

    def validate(step: int) -> dict[str, Any]:
        val = task.evaluate(module, val_loader)
        append_metrics(metrics_path, {"split": "val", "step": step, **val})
        task.plot_curves(read_metrics(metrics_path), run_dir / "curves.png")
        return val

    module.train()
    bar = tqdm(total=stop, initial=start, desc=f"train {task.section}", unit="step",
               disable=not (progress and dist.main), mininterval=1.0, dynamic_ncols=True)
    train_time, samples, val = 0.0, 0, None
    step = start
    tick = time.perf_counter()
    try:
        for windows in loader:
            step += 1
            out, failure = None, None
            try:
                out = net(windows)
            except LossError as exc:
                failure = str(exc)
            if dist.any(failure is not None):
                raise errors.stopped(
                    f"step {step}: {failure or 'a non-finite loss on another rank'}; training stopped without "
                    f"writing a checkpoint from this state; last good checkpoint: {last_good or 'none'} "
                    "(continue from it with --resume)")
            optimizer.zero_grad(set_to_none=True)
            out.loss.backward()
            clip = optim.grad_clip_norm
            grad_norm = torch.nn.utils.clip_grad_norm_(params, clip if clip else float("inf"))
            if dist.any(not bool(torch.isfinite(grad_norm))):
                raise errors.stopped(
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
                append_metrics(metrics_path, record)
                bar.set_postfix(**task.postfix(out.metrics), sps=f"{record['samples_per_s']:.1f}", refresh=False)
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
        val = val or task.evaluate(module, val_loader)
        last_losses = [r["loss"] for r in train_records[-10:]]
        figures = {
            "loss_first": train_records[0]["loss"] if train_records else None,
            "loss_last": float(np.mean(last_losses)) if last_losses else None,
            **task.figures(module, FinalContext(train_windows, val_windows, val, records, batch, dist)),
            "samples_per_s": samples / train_time if train_time > 0 else None,
            "steps": step,
            "total_steps": total,
            "world_size": dist.world,
            "code_revision": code_revision(),
            "train_windows": len(train_windows),
            "val_windows": len(val_windows),
            "wall_s": round(time.perf_counter() - started, 2),
        }
    dist.barrier()
    return TrainResult(run_dir, (run_dir / LAST).resolve(), figures)
