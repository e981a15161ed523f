"""Pseudo-depth targets for data without sensor depth: a monocular estimate aligned to sparse metric depth.

The paper (after DN-Splatter) aligns a monocular depth estimate D_mono, which has no metric scale, to a sparse
metric map D_sparse (from SfM over the views and poses of the camera) by closed-form linear least squares over
the sparse pixels P:

    a, b = argmin_{a,b} sum_{p in P} (a * D_mono(p) + b - D_sparse(p))^2,      target = a * D_mono + b

No monocular model is bundled (none installs offline, shared/notes/pretrained-weights.md): a dataset that
wants this target carries `depth_mono.<camera>` (any scale, float) and `depth_sparse_mm.<camera>` (uint16
millimetres, 0 = no point) arrays in its episodes, written by the user's own estimator and SfM.
"""

from __future__ import annotations

import torch

MIN_POINTS = 2  # two unknowns


class DepthAlignmentError(ValueError):
    """Too few sparse points, or a constant monocular estimate over them: the alignment has no unique solution."""


def align_depth(mono: torch.Tensor, sparse: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per image (a, b) of the least-squares fit a * mono + b ~ sparse over pixels where sparse is valid.

    mono, sparse: (B, H, W) or (H, W); sparse valid where finite and > 0. Returns a, b of shape (B,) (or scalars).
    """
    if mono.shape != sparse.shape:
        raise DepthAlignmentError(f"monocular {tuple(mono.shape)} and sparse {tuple(sparse.shape)} depth differ in shape")
    single = mono.ndim == 2
    m, s = (mono[None], sparse[None]) if single else (mono, sparse)
    m, s = m.flatten(1).double(), s.flatten(1).double()
    valid = torch.isfinite(s) & (s > 0) & torch.isfinite(m)
    w = valid.double()
    n = w.sum(1)
    if bool((n < MIN_POINTS).any()):
        raise DepthAlignmentError(f"depth alignment needs at least {MIN_POINTS} sparse points per image, got "
                                  f"{n.long().tolist()}")
    m0, s0 = torch.where(valid, m, 0.0), torch.where(valid, s, 0.0)
    sm, ss, smm, sms = m0.sum(1), s0.sum(1), (m0 * m0).sum(1), (m0 * s0).sum(1)
    det = n * smm - sm * sm  # n^2 * var(mono over the points)
    if bool((det.abs() <= 1e-12 * n * n * (smm / n).clamp_min(1e-12)).any()):
        raise DepthAlignmentError("the monocular estimate is constant over the sparse points: no unique alignment")
    a = (n * sms - sm * ss) / det
    b = (ss - a * sm) / n
    a, b = a.to(mono.dtype), b.to(mono.dtype)
    return (a[0], b[0]) if single else (a, b)


def pseudo_depth(mono: torch.Tensor, sparse: torch.Tensor) -> torch.Tensor:
    """The aligned target a * mono + b (metres; 0 where that is not positive, i.e. no usable depth)."""
    a, b = align_depth(mono, sparse)
    shape = (-1,) + (1,) * (mono.ndim - 1) if mono.ndim == 3 else ()
    target = a.reshape(shape) * mono + b.reshape(shape)
    return torch.where(target > 0, target, torch.zeros_like(target))
