"""One SSM-VLA training/validation step on a batch of VlaWindows: inputs -> model -> losses + metrics.

    module = VlaModule(vla_preset("tiny"), stats)       # builds LPIPS (and the frozen image encoder if asked)
    step = module(batch)                                # a collated VlaWindows batch (data.py)
    step.loss.backward(); step.metrics["latent_accuracy"]

What a batch holds (data.py): `features` (B, cameras, H, C, g, g) cached frozen features, `language` (B, 384),
`proprio` (B, 7) raw, `actions` (B, A, 7) raw with `action_valid` (B, A); with stage 1 `current_rgb` /
`next_rgb` (B, h, w, 3) uint8 and `next_depth` (B, h, w) metres of the vision camera (resized here to
vision.size, as the policy does at inference); with stage 2 `latent_tokens` (B, N, T) and `latent_valid` (B,).
Actions and proprio are normalised here with the dataset's statistics (the model's Normalizer), so the
policy de-normalises with the very same numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from ssm_vla.frames import resize_square
from ssm_vla.lam.metrics import depth_absrel, image_mse, psnr_of_mse
from ssm_vla.vla.config import VlaConfig
from ssm_vla.vla.depth import DepthAlignmentError, pseudo_depth
from ssm_vla.vla.flow import interpolate, sample_time
from ssm_vla.vla.losses import (
    VlaLossTerms,
    flow_loss,
    latent_loss,
    regression_loss,
    total_loss,
    vision_loss,
)
from ssm_vla.vla.model import FrameOutput, NormStats, TrunkStates, VlaInputError, VlaModel, check_features


@dataclass
class VlaInputs:
    features: torch.Tensor  # (B, cameras, H, C, g, g)
    language: torch.Tensor  # (B, 384)
    proprio: torch.Tensor  # (B, 7) raw
    actions: torch.Tensor  # (B, A, 7) normalised
    action_valid: torch.Tensor  # (B, A) bool
    current_rgb: torch.Tensor | None  # (B, 3, S, S) [0, 1], S = vision.size
    next_rgb: torch.Tensor | None
    next_depth: torch.Tensor | None  # (B, S, S) metres (0 = no return)
    tokens: torch.Tensor | None  # (B, N, T) int64
    latent_valid: torch.Tensor | None  # (B,) bool


@dataclass
class VlaStep:
    loss: torch.Tensor
    terms: VlaLossTerms
    metrics: dict[str, float]
    states: TrunkStates
    frame: FrameOutput | None
    latent_logits: torch.Tensor | None
    inputs: VlaInputs


def _frames(batch: Mapping[str, Any], key: str, size: int, depth: bool) -> torch.Tensor:
    if key not in batch:
        raise VlaInputError(f"batch has no {key!r} (needed by the VisualCoT stage); its keys: "
                            f"{', '.join(sorted(map(str, batch)))}")
    x = batch[key]
    try:
        if depth:
            return resize_square(x.float(), size, depth=True)
        if x.dtype != torch.uint8 or x.shape[-1] != 3:
            raise VlaInputError(f"{key}: expected uint8 RGB (B, h, w, 3), got {x.dtype} {tuple(x.shape)}")
        return resize_square(x.movedim(-1, -3).float() / 255.0, size)
    except ValueError as exc:
        if isinstance(exc, VlaInputError):
            raise
        raise VlaInputError(f"{key}: {exc}") from None


def inputs_from_batch(batch: Mapping[str, Any], model: VlaModel, device: torch.device) -> VlaInputs:
    cfg = model.config
    for key in ("features", "language", "proprio", "actions", "action_valid"):
        if key not in batch:
            raise VlaInputError(f"batch has no {key!r}; its keys: {', '.join(sorted(map(str, batch)))}")
    check_features(batch["features"], cfg, "batch features")
    a = cfg.action
    actions = batch["actions"]
    if actions.ndim != 3 or tuple(actions.shape[1:]) != (a.horizon, model.action_dim):
        raise VlaInputError(f"batch actions: expected (B, {a.horizon}, {model.action_dim}) (action.horizon rows), "
                            f"got {tuple(actions.shape)}")
    current = next_rgb = next_depth = None
    if cfg.uses_vision:
        s = cfg.vision.size
        current = _frames(batch, "current_rgb", s, depth=False).to(device)
        next_rgb = _frames(batch, "next_rgb", s, depth=False).to(device)
        if cfg.predicts_depth:
            if cfg.vision.depth_target == "pseudo":
                mono = _frames(batch, "next_depth_mono", s, depth=True)
                sparse = _frames(batch, "next_depth_sparse", s, depth=True)
                try:
                    next_depth = pseudo_depth(mono, sparse).to(device)
                except DepthAlignmentError as exc:
                    raise VlaInputError(f"pseudo-depth target: {exc}") from None
            else:
                next_depth = _frames(batch, "next_depth", s, depth=True).to(device)
    tokens = latent_valid = None
    if cfg.uses_latent:
        z = cfg.latent
        if "latent_tokens" not in batch:
            raise VlaInputError("batch has no 'latent_tokens' (the F-LAM's tokens; latent.enabled is on)")
        tokens = batch["latent_tokens"].long().to(device)
        if tuple(tokens.shape[1:]) != (z.future, z.tokens_per_frame):
            raise VlaInputError(f"latent_tokens: expected (B, {z.future}, {z.tokens_per_frame}), got "
                                f"{tuple(tokens.shape)}")
        latent_valid = batch["latent_valid"].bool().to(device)
    return VlaInputs(
        features=batch["features"].float().to(device), language=batch["language"].float().to(device),
        proprio=batch["proprio"].float().to(device),
        actions=model.normalizer.actions(actions.float().to(device)),
        action_valid=batch["action_valid"].bool().to(device), current_rgb=current, next_rgb=next_rgb,
        next_depth=next_depth, tokens=tokens, latent_valid=latent_valid)


class VlaModule(nn.Module):
    """The trainable VlaModel (`.model`) with LPIPS for the vision loss (frozen; not in checkpoints)."""

    def __init__(self, config: VlaConfig, stats: NormStats, action_dim: int = 7, lpips: nn.Module | None = None) -> None:
        super().__init__()
        self.config = config
        self.model = VlaModel(config, stats, action_dim)
        if lpips is None and config.uses_vision:
            from ssm_vla.encoders import LPIPS

            lpips = LPIPS(config.loss.lpips_net)
        self.lpips = lpips

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def forward(self, batch: Mapping[str, Any]) -> VlaStep:
        model, cfg = self.model, self.config
        x = inputs_from_batch(batch, model, self.device)
        states = model.trunk_states(x.features, x.language, x.proprio)
        if cfg.action.head == "flow":
            noise = torch.randn_like(x.actions)
            t = sample_time(x.actions.shape[0], cfg.action.time_beta, x.actions.device)
            x_t, target = interpolate(x.actions, noise, t)
            condition = model.flow_head.condition(states.action)
            action = flow_loss(model.velocity(x_t, t, condition), target, x.action_valid)
        else:
            action = regression_loss(model.sample_actions(states), x.actions, x.action_valid)
        logits = latent = None
        if cfg.uses_latent:
            logits = model.latent_logits(states)
            latent = latent_loss(logits, x.tokens, x.latent_valid)
        frame = vision = None
        if cfg.uses_vision:
            frame = model.decode_frame(states, x.current_rgb)
            vision = vision_loss(frame.rgb, frame.depth, x.next_rgb, x.next_depth, self.lpips, cfg.loss)
        terms = total_loss(action, latent, vision, cfg.loss)
        metrics = terms.as_floats()
        with torch.no_grad():
            if logits is not None:
                metrics.update(latent_figures(logits, x.tokens, x.latent_valid))
            if frame is not None:
                metrics.update(frame_figures(frame, x))
        return VlaStep(terms.total, terms, metrics, states, frame, logits, x)


def latent_figures(logits: torch.Tensor, tokens: torch.Tensor, valid: torch.Tensor) -> dict[str, float]:
    hits = (logits.argmax(-1) == tokens).float().mean((1, 2))
    w = valid.float()
    return {"latent_accuracy": float((hits * w).sum() / w.sum()) if w.sum() > 0 else float("nan"),
            "latent_windows": int(w.sum())}


def frame_errors(frame: FrameOutput, x: VlaInputs) -> torch.Tensor:
    """(B, 2): each window's squared error of the VisualCoT frame and of copying the current frame."""
    return torch.stack([image_mse(frame.rgb, x.next_rgb), image_mse(x.current_rgb, x.next_rgb)], 1)


def frame_figures(frame: FrameOutput, x: VlaInputs) -> dict[str, float]:
    errors = frame_errors(frame, x)
    psnr, mse = psnr_of_mse(errors).mean(0), errors.mean(0)
    out = {"psnr_next_rgb": float(psnr[0]), "psnr_next_rgb_copy": float(psnr[1]),
           "mse_next_rgb": float(mse[0]), "mse_next_rgb_copy": float(mse[1])}
    if frame.depth is not None and x.next_depth is not None:
        out["next_depth_absrel"] = float(depth_absrel(frame.depth, x.next_depth))
    return out
