"""Training checkpoints of every model family: safetensors + JSON, written atomically, resumable.

Layout of a run directory:

    RUN/
      checkpoints/step_0000200/
        model.safetensors        the trainable model's state_dict() (buffers included; frozen encoders and LPIPS
                                 are rebuilt from the config)
        optimizer.safetensors    every tensor of the AdamW state, flattened: "state.<param index>.<name>"
        optimizer.json           the rest of the optimiser state (param groups, non-tensor state entries)
                                 and the name and shape of each optimised parameter, in order
        rng.safetensors          torch's CPU (and CUDA) RNG state, so a resumed run draws what a straight one would
        config.json              {"<family>": its config (e.g. "lam": LamConfig), "train": TrainConfig} as mappings
        trainer.json             step, epoch, seed, LR-scheduler state, the metrics at that step, the code revision
      last -> checkpoints/step_0000200     symlink to the last good checkpoint
      metrics.jsonl, curves.png

A checkpoint is written into `checkpoints/.tmp-step_...` and renamed into place only when every file is on
disk; `last` is then replaced atomically (a new symlink renamed over the old). A killed run therefore leaves
either the old or the new checkpoint as `last`, never a half-written one.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from ssm_vla.training.errors import RunError

FILES = ("model.safetensors", "optimizer.safetensors", "optimizer.json", "rng.safetensors", "config.json",
         "trainer.json")
# What inference needs: a checkpoint exported for deployment (a bundled policy) carries only these.
WEIGHTS_FILES = ("model.safetensors", "config.json", "trainer.json")
LAST = "last"
CHECKPOINTS = "checkpoints"


def step_dir_name(step: int) -> str:
    return f"step_{step:07d}"


def flatten_optimizer_state(state: dict[str, Any], param_names: list[str],
                            params: list[torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimizer.state_dict() -> (tensors for safetensors, JSON-able rest)."""
    tensors: dict[str, torch.Tensor] = {}
    plain_state: dict[str, dict[str, Any]] = {}
    for index, entry in state["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{index}.{name}"] = value.detach().cpu().contiguous()
            else:
                plain_state.setdefault(str(index), {})[name] = value
    rest = {"param_groups": state["param_groups"], "state": plain_state,
            "params": [{"name": n, "shape": list(p.shape)} for n, p in zip(param_names, params)]}
    return tensors, rest


def unflatten_optimizer_state(tensors: dict[str, torch.Tensor], rest: dict[str, Any], param_names: list[str],
                              params: list[torch.Tensor], where: str,
                              error: type[RunError] = RunError) -> dict[str, Any]:
    """The inverse of flatten_optimizer_state, checked against the parameters being optimised now."""
    saved = [(p["name"], tuple(p["shape"])) for p in rest["params"]]
    current = [(n, tuple(p.shape)) for n, p in zip(param_names, params)]
    if saved != current:
        missing = sorted({n for n, _ in current} - {n for n, _ in saved})
        unexpected = sorted({n for n, _ in saved} - {n for n, _ in current})
        shapes = [f"{n}: checkpoint {s} vs model {dict(current)[n]}" for n, s in saved
                  if n in dict(current) and dict(current)[n] != s]
        raise error(f"{where}: optimiser state is for other parameters: missing {missing}, unexpected "
                          f"{unexpected}, shape mismatches {shapes}")
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        _, index, name = key.split(".", 2)
        state.setdefault(int(index), {})[name] = value
    for index, entry in rest["state"].items():
        state.setdefault(int(index), {}).update(entry)
    return {"state": state, "param_groups": rest["param_groups"]}


def _read_json(path: Path, error: type[RunError] = RunError) -> dict[str, Any]:
    if not path.exists():
        raise error(f"{path}: missing from the checkpoint")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON: {exc}") from None


def _read_tensors(path: Path, error: type[RunError] = RunError) -> dict[str, torch.Tensor]:
    if not path.exists():
        raise error(f"{path}: missing from the checkpoint")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise error(f"{path}: cannot read safetensors: {exc}") from None


@dataclass
class Checkpoint:
    path: Path
    config: dict[str, Any]  # {"<family>": ..., "train": ...}
    trainer: dict[str, Any]
    error: type[RunError] = RunError  # what reading its parts raises

    @property
    def step(self) -> int:
        return int(self.trainer["step"])

    def model_state(self) -> dict[str, torch.Tensor]:
        return _read_tensors(self.path / "model.safetensors", self.error)

    def optimizer_state(self, param_names: list[str], params: list[torch.Tensor]) -> dict[str, Any]:
        tensors = _read_tensors(self.path / "optimizer.safetensors", self.error)
        rest = _read_json(self.path / "optimizer.json", self.error)
        return unflatten_optimizer_state(tensors, rest, param_names, params, str(self.path), self.error)

    def rng_state(self) -> dict[str, torch.Tensor]:
        return _read_tensors(self.path / "rng.safetensors", self.error)


def resolve_checkpoint(path: str | Path, what: str = "training", error: type[RunError] = RunError) -> Path:
    """A run directory (its `last`) or a checkpoint directory -> the checkpoint directory."""
    path = Path(path)
    if not path.exists():
        raise error(f"{path}: no such run or checkpoint directory")
    if (path / "model.safetensors").exists() or (path / "config.json").exists():
        return path
    last = path / LAST
    if last.exists():
        return last.resolve()
    if (path / CHECKPOINTS).is_dir():
        raise error(f"{path}: has no '{LAST}' checkpoint (training never reached its first checkpoint?)")
    raise error(f"{path}: neither a {what} run directory (with '{LAST}') nor a checkpoint directory")


def open_checkpoint(path: str | Path, section: str, what: str | None = None,
                    error: type[RunError] = RunError, resumable: bool = False) -> Checkpoint:
    """Read a checkpoint's JSON parts (tensors load on demand); every missing file is named. `section`: the
    config key of the model family ("lam", "vla"); a checkpoint of another family is refused, naming both.
    `resumable`: training goes on from it, so the optimiser and RNG states must be there too."""
    what = what or section.upper()
    directory = resolve_checkpoint(path, what, error)
    missing = [f for f in (FILES if resumable else WEIGHTS_FILES) if not (directory / f).exists()]
    if missing:
        raise error(f"{directory}: incomplete checkpoint, missing {', '.join(missing)}")
    config = _read_json(directory / "config.json", error)
    if section not in config:
        others = [k for k in config if k != "train"]
        raise error(f"{directory / 'config.json'}: no '{section}' section (not a {what} checkpoint"
                    + (f"; it is a {others[0]!r} one)" if others else ")"))
    return Checkpoint(directory, config, _read_json(directory / "trainer.json", error), error)


def write_checkpoint(run_dir: Path, step: int, model_state: dict[str, torch.Tensor],
                     optimizer_tensors: dict[str, torch.Tensor], optimizer_rest: dict[str, Any],
                     rng: dict[str, torch.Tensor], config: dict[str, Any], trainer: dict[str, Any],
                     keep: int = 3) -> Path:
    """Write checkpoint `step` atomically, point `last` at it, and drop all but the newest `keep`."""
    root = run_dir / CHECKPOINTS
    root.mkdir(parents=True, exist_ok=True)
    final = root / step_dir_name(step)
    tmp = root / f".tmp-{step_dir_name(step)}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    save_file({k: v.detach().cpu().contiguous() for k, v in model_state.items()}, str(tmp / "model.safetensors"))
    save_file(optimizer_tensors, str(tmp / "optimizer.safetensors"))
    save_file(rng, str(tmp / "rng.safetensors"))
    (tmp / "optimizer.json").write_text(json.dumps(optimizer_rest), encoding="utf-8")
    (tmp / "config.json").write_text(json.dumps(config, indent=1), encoding="utf-8")
    (tmp / "trainer.json").write_text(json.dumps(trainer, indent=1), encoding="utf-8")
    for file in tmp.iterdir():  # on disk before the rename makes it visible
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
    if final.exists():  # a checkpoint of the same step from an earlier, resumed-over attempt
        shutil.rmtree(final)
    tmp.rename(final)
    link = run_dir / f".{LAST}.tmp"
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(Path(CHECKPOINTS) / final.name)
    os.replace(link, run_dir / LAST)
    if keep > 0:
        for old in sorted(p for p in root.iterdir() if p.name.startswith("step_"))[:-keep]:
            shutil.rmtree(old)
    return final
