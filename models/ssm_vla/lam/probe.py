"""The action probe: do a LAM's discrete tokens say what the robot did? (The issue's `action_probe_r2`.)

A ridge regression from one-hot latent tokens to the recorded actions, fitted on training episodes and scored
(R^2) on held-out episodes. Three choices make it a measure of the tokens rather than of the probe:

- **Targets at the keyframe rate.** z_{t+k} explains s_t -> s_{t+kK}; the probe's targets are the actions
  aggregated over each keyframe interval: per-step deltas summed (the motion from s_{t+(k-1)K} to s_{t+kK}),
  absolute columns (the gripper opening, absolute poses or joints) taken at the keyframe. Single 0.1 s
  steps carry measurement noise no image pair can explain.
- **Scored per group.** Translation, rotation and gripper (arm and gripper for joint spaces) are reported
  apart as well as together: a near-constant rotation column, or a gripper distribution that differs between
  the training and held-out episodes, would otherwise hide what the tokens do carry.
- **Ridge chosen on training episodes only**, by leave-episodes-out cross-validation over a grid: the
  held-out episodes are used once, to score. N*T*codebook one-hot features (384 for the paper's values)
  against a few hundred correlated windows overfit at a fixed small ridge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ssm_vla.action_space import ActionSpace, column_groups, delta_columns

RIDGE_GRID: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)


def token_features(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """One-hot latent tokens (B, ...) -> (B, prod(...) * codebook_size) float, the probe's input."""
    return F.one_hot(indices.long(), codebook_size).flatten(1).float()


def keyframe_targets(actions: torch.Tensor, future: int, stride: int, deltas: Sequence[int]) -> torch.Tensor:
    """(M, >= N*K, D) per-step actions -> (M, N, D): per keyframe interval, delta columns summed and absolute
    columns taken at the keyframe. Works on normalised actions too (the sum of affine maps is affine)."""
    if actions.ndim != 3 or actions.shape[1] < future * stride:
        raise ValueError(f"keyframe_targets: expected (M, >= {future * stride}, D) actions, got {tuple(actions.shape)}")
    chunks = actions[:, : future * stride].reshape(actions.shape[0], future, stride, actions.shape[2])
    out = chunks[:, :, -1].clone()
    if deltas:
        cols = list(deltas)
        out[..., cols] = chunks[..., cols].sum(2)
    return out


@dataclass(frozen=True)
class RidgeFit:
    """y ~ (x - x_mean) weights + y_mean; the bias is not regularised."""

    weights: torch.Tensor
    x_mean: torch.Tensor
    y_mean: torch.Tensor

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        return (x.double() - self.x_mean) @ self.weights + self.y_mean


def ridge_fit(x: torch.Tensor, y: torch.Tensor, ridge: float) -> RidgeFit:
    x, y = x.double(), y.double().flatten(1)
    x_mean, y_mean = x.mean(0), y.mean(0)
    xc, yc = x - x_mean, y - y_mean
    gram = xc.t() @ xc + ridge * x.shape[0] * torch.eye(xc.shape[1], dtype=xc.dtype)
    return RidgeFit(torch.linalg.solve(gram, xc.t() @ yc), x_mean, y_mean)


def r2_per_output(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """R^2 of each output column (NaN where the target is constant)."""
    target = target.double().flatten(1)
    ss_res = (target - pred.double()).pow(2).sum(0)
    ss_tot = (target - target.mean(0)).pow(2).sum(0)
    out = 1.0 - ss_res / ss_tot
    out[ss_tot <= 1e-12] = math.nan
    return out


def _nanmean(values: torch.Tensor) -> float:
    keep = ~torch.isnan(values)
    return float(values[keep].mean()) if bool(keep.any()) else math.nan


def linear_probe_r2(x_train: torch.Tensor, y_train: torch.Tensor, x_val: torch.Tensor, y_val: torch.Tensor,
                    ridge: float = 1e-3) -> float:
    """R^2 on (x_val, y_val) of a ridge regression fitted on (x_train, y_train), averaged over the outputs
    (sklearn's "uniform_average"); outputs constant on the validation set are skipped."""
    if x_train.shape[0] != y_train.shape[0] or x_val.shape[0] != y_val.shape[0]:
        raise ValueError("linear_probe_r2: features and targets must have the same number of rows")
    return _nanmean(r2_per_output(ridge_fit(x_train, y_train, ridge).predict(x_val), y_val))


def choose_ridge(x: torch.Tensor, y: torch.Tensor, groups: torch.Tensor, grid: Sequence[float] = RIDGE_GRID,
                 folds: int = 5) -> float:
    """The ridge of `grid` with the best mean R^2 over leave-episodes-out folds of the training set.

    groups: (M,) episode of each row; whole episodes go to one fold (windows of an episode are correlated).
    With fewer than two episodes there is nothing to hold out and the smallest ridge is returned.
    """
    episodes = torch.unique(groups)
    if episodes.numel() < 2:
        return float(grid[0])
    folds = min(folds, episodes.numel())
    fold_of = {int(e): i % folds for i, e in enumerate(episodes.tolist())}
    fold = torch.tensor([fold_of[int(g)] for g in groups.tolist()])
    best, best_score = float(grid[0]), -math.inf
    for ridge in grid:
        scores = []
        for f in range(folds):
            held = fold == f
            if bool(held.all()) or not bool(held.any()):
                continue
            scores.append(_nanmean(r2_per_output(ridge_fit(x[~held], y[~held], ridge).predict(x[held]), y[held])))
        score = _nanmean(torch.tensor(scores, dtype=torch.float64))
        if score > best_score:
            best, best_score = float(ridge), score
    return best


@dataclass(frozen=True)
class ProbeResult:
    r2: float  # held-out R^2 over every keyframe target column
    r2_groups: dict[str, float]  # the same per group (translation, rotation, gripper / arm, gripper)
    r2_train: float  # in-sample R^2 (how much a probe can fit at all)
    ridge: float  # chosen by leave-episodes-out cross-validation on the training windows
    train_windows: int
    val_windows: int

    def figures(self, prefix: str = "action_probe") -> dict[str, float | int]:
        out: dict[str, float | int] = {f"{prefix}_r2": self.r2}
        out.update({f"{prefix}_r2_{name}": value for name, value in self.r2_groups.items()})
        out.update({f"{prefix}_r2_train": self.r2_train, f"{prefix}_ridge": self.ridge,
                    f"{prefix}_train_windows": self.train_windows, f"{prefix}_val_windows": self.val_windows})
        return out


def action_probe_from_tokens(train_tokens: torch.Tensor, train_actions: torch.Tensor, train_episodes: torch.Tensor,
                             val_tokens: torch.Tensor, val_actions: torch.Tensor, codebook_size: int,
                             space: ActionSpace, future: int, stride: int,
                             grid: Sequence[float] = RIDGE_GRID) -> ProbeResult:
    """The probe on tokens (M, ...) int and per-step actions (M, >= N*K, D) (normalised or not)."""
    if train_tokens.shape[0] < 2 or val_tokens.shape[0] < 2:
        raise ValueError(f"action probe: needs at least 2 training and 2 held-out windows, got "
                         f"{train_tokens.shape[0]} and {val_tokens.shape[0]}")
    deltas = delta_columns(space)
    y_tr = keyframe_targets(train_actions, future, stride, deltas)  # (M, N, D)
    y_va = keyframe_targets(val_actions, future, stride, deltas)
    x_tr, x_va = token_features(train_tokens, codebook_size), token_features(val_tokens, codebook_size)
    ridge = choose_ridge(x_tr, y_tr.flatten(1), train_episodes, grid)
    fit = ridge_fit(x_tr, y_tr.flatten(1), ridge)
    per_val = r2_per_output(fit.predict(x_va), y_va.flatten(1)).reshape(future, -1)
    per_train = r2_per_output(fit.predict(x_tr), y_tr.flatten(1))
    groups = {name: _nanmean(per_val[:, cols].flatten()) for name, cols in column_groups(space).items()}
    return ProbeResult(r2=_nanmean(per_val.flatten()), r2_groups=groups, r2_train=_nanmean(per_train), ridge=ridge,
                       train_windows=int(train_tokens.shape[0]), val_windows=int(val_tokens.shape[0]))
