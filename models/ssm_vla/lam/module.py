"""One LAM training/validation step on a WindowDataset batch: frames -> frozen features -> LAM -> losses + metrics.

    module = LamModule(lam_preset("tiny"))           # builds the frozen image encoder and LPIPS named by the config
    step = forward_batch(module, batch)              # batch: a collated WindowDataset batch
    step.loss.backward(); step.metrics["psnr_rgb"]   # also psnr_rgb_copy, depth_absrel, codebook_perplexity, ...

What it reads, per camera in config.cameras (the paper's LAM uses the static camera: "scene"):
`history.rgb.<cam>` (B, H, h, w, 3) uint8 - its last frame is the current frame s_t; `future.rgb.<cam>`
(B, N, h, w, 3) and, with depth supervision, `future.depth.<cam>` (B, N, h, w) metres (0 = no return). Frames of
another square size are resized to image_size (RGB: antialiased bilinear; depth: nearest, so a missing return
never blends into a valid one). With `history.features.<cam>` and `future.features.<cam>` in the batch as well
(frozen features at image_size), those are used instead of running the encoder. Several cameras are stacked
along the batch. Checkpoints hold `module.model.state_dict()` only: the frozen parts are rebuilt from the config.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from ssm_vla.frames import resize_square
from ssm_vla.lam.config import LamConfig, LamConfigError
from ssm_vla.lam.losses import LossTerms, reconstruction_loss
from ssm_vla.lam.metrics import depth_absrel, psnr
from ssm_vla.lam.model import LamInputError, LamOutput, LatentActionModel


@dataclass
class LamFrames:
    current_rgb: torch.Tensor  # (B, 3, S, S) float [0, 1]
    future_rgb: torch.Tensor  # (B, N, 3, S, S) float [0, 1]
    future_depth: torch.Tensor | None  # (B, N, S, S) metres
    features: torch.Tensor | None  # (B, N+1, C, h, w) if the batch carried cached features


@dataclass
class LamStep:
    loss: torch.Tensor  # scalar to backpropagate
    terms: LossTerms
    metrics: dict[str, float]
    output: LamOutput
    frames: LamFrames


def build_frozen_encoder(config: LamConfig) -> nn.Module:
    """The frozen image encoder config.image_encoder names, checked against the feature size the config states."""
    from ssm_vla.encoders import build_image_encoder

    spec = config.image_encoder
    encoder = build_image_encoder(spec.name, **spec.options)
    if (encoder.feature_dim, encoder.stride) != (spec.feature_dim, spec.feature_stride):
        raise LamConfigError(
            f"image_encoder {spec.name} with options {spec.options} gives {encoder.feature_dim} channels at stride "
            f"{encoder.stride}, but the LamConfig states feature_dim={spec.feature_dim}, "
            f"feature_stride={spec.feature_stride}")
    encoder.check_size(config.image_size, config.image_size)
    return encoder


def _images(x: Any, what: str) -> torch.Tensor:
    """(..., H, W, 3) uint8 or [0, 1] float RGB -> (..., 3, H, W) float [0, 1], with errors naming the problem."""
    if not isinstance(x, torch.Tensor):
        raise LamInputError(f"{what}: expected a tensor (..., H, W, 3), got {type(x).__name__}")
    if x.shape[-1] != 3:
        if x.ndim >= 3 and x.shape[-3] == 3:
            raise LamInputError(f"{what}: got channels-first frames {tuple(x.shape)}; WindowDataset frames are "
                                "channels-last (..., H, W, 3) RGB")
        raise LamInputError(f"{what}: expected RGB frames (..., H, W, 3), got shape {tuple(x.shape)}")
    if x.dtype == torch.uint8:
        x = x.float() / 255.0
    elif x.dtype.is_floating_point:
        lo, hi = float(x.min()), float(x.max())
        if lo < 0.0 or hi > 1.0:
            raise LamInputError(f"{what}: float frames must be RGB in [0, 1], got [{lo:.3g}, {hi:.3g}] "
                                "(0..255 floats? pass uint8)")
        x = x.float()
    else:
        raise LamInputError(f"{what}: expected uint8 or float RGB, got dtype {x.dtype}")
    return x.movedim(-1, -3)


def _resize(x: torch.Tensor, size: int, config: LamConfig, what: str, depth: bool) -> torch.Tensor:
    """Resize (..., H, W) / (..., C, H, W) square frames to size x size; refuse what would distort or was not asked."""
    h, w = x.shape[-2:]
    if (h, w) == (size, size):
        return x
    if not config.resize_frames:
        raise LamInputError(f"{what}: frames are {h}x{w}, the LAM takes {size}x{size} (LamConfig.image_size) and "
                            "resize_frames is off")
    try:
        return resize_square(x, size, depth)
    except ValueError as exc:
        raise LamInputError(f"{what}: {exc}") from None


def frames_from_batch(batch: Mapping[str, Any], config: LamConfig) -> LamFrames:
    """The LAM's inputs and targets from a collated WindowDataset batch (see the module docstring)."""
    parts: dict[str, list[torch.Tensor]] = {"current": [], "future": [], "depth": [], "features": []}
    for cam in config.cameras:
        h_key, f_key = f"history.rgb.{cam}", f"future.rgb.{cam}"
        if h_key not in batch or f_key not in batch:
            if f"history.features.{cam}" in batch:
                raise LamInputError(
                    f"batch has cached features for camera {cam!r} but no frames ({h_key}, {f_key}): the LAM's "
                    "reconstruction targets are frames, and WindowDataset(features=...) replaces them")
            raise LamInputError(f"batch has no {h_key} / {f_key} (camera {cam!r} from LamConfig.cameras); "
                                f"its keys: {', '.join(sorted(map(str, batch)))}")
        history, future = batch[h_key], batch[f_key]
        if not isinstance(history, torch.Tensor) or history.ndim != 5:
            raise LamInputError(f"{h_key}: expected (B, H, h, w, 3) frames, got "
                                f"{getattr(history, 'shape', type(history).__name__)}")
        if not isinstance(future, torch.Tensor) or future.ndim != 5 or future.shape[1] != config.future:
            raise LamInputError(
                f"{f_key}: expected (B, {config.future}, h, w, 3) - N = LamConfig.future = {config.future} keyframes "
                f"(build the WindowSpec with future={config.future}) - got "
                f"{tuple(getattr(future, 'shape', ()))}")
        current = _resize(_images(history[:, -1], h_key), config.image_size, config, h_key, depth=False)
        parts["current"].append(current)
        parts["future"].append(_resize(_images(future, f_key), config.image_size, config, f_key, depth=False))
        if config.depth_supervision:
            d_key = f"future.depth.{cam}"
            if d_key not in batch:
                raise LamInputError(f"batch has no {d_key}: depth supervision is on (depth_supervision=False "
                                    "is the paper's w/o-Depth ablation)")
            depth = batch[d_key]
            if depth.shape != future.shape[:-1]:
                raise LamInputError(f"{d_key}: expected {tuple(future.shape[:-1])} (metres, one per RGB frame), "
                                    f"got {tuple(depth.shape)}")
            parts["depth"].append(_resize(depth.float(), config.image_size, config, d_key, depth=True))
        hf, ff = f"history.features.{cam}", f"future.features.{cam}"
        if hf in batch and ff in batch:
            parts["features"].append(torch.cat([batch[hf][:, -1:], batch[ff]], dim=1).float())
    if parts["features"] and len(parts["features"]) != len(config.cameras):
        raise LamInputError("batch has cached features for only some of the cameras in LamConfig.cameras")
    return LamFrames(
        current_rgb=torch.cat(parts["current"]), future_rgb=torch.cat(parts["future"]),
        future_depth=torch.cat(parts["depth"]) if parts["depth"] else None,
        features=torch.cat(parts["features"]) if parts["features"] else None)


class LamModule(nn.Module):
    """The trainable LatentActionModel (`.model`) with its frozen image encoder and LPIPS."""

    def __init__(self, config: LamConfig, image_encoder: nn.Module | None = None, lpips: nn.Module | None = None,
                 build_encoder: bool = True) -> None:
        super().__init__()
        self.config = config
        self.model = LatentActionModel(config)
        if image_encoder is None and build_encoder:
            image_encoder = build_frozen_encoder(config)
        self.image_encoder = image_encoder
        if lpips is None:
            from ssm_vla.encoders import LPIPS

            lpips = LPIPS(config.loss.lpips_net)
        self.lpips = lpips

    def encode_frames(self, rgb: torch.Tensor) -> torch.Tensor:
        """Frozen features of frames (B, F, 3, S, S) float [0, 1] -> (B, F, C, h, w)."""
        if self.image_encoder is None:
            raise LamInputError("no frozen image encoder (built with build_encoder=False) and the batch has no "
                                "cached features")
        b, f = rgb.shape[:2]
        features = self.image_encoder.encode(rgb.flatten(0, 1))
        return features.reshape(b, f, *features.shape[1:])

    def forward(self, batch: Mapping[str, Any]) -> LamStep:
        cfg = self.config
        device = next(self.model.parameters()).device
        frames = frames_from_batch(batch, cfg)
        frames = LamFrames(*(None if t is None else t.to(device) for t in
                             (frames.current_rgb, frames.future_rgb, frames.future_depth, frames.features)))
        features = frames.features
        if features is None:
            features = self.encode_frames(torch.cat([frames.current_rgb[:, None], frames.future_rgb], dim=1))
        rgb_in = frames.current_rgb if cfg.transformer.decoder_pixel_input else None
        out = self.model(features, rgb_in)
        terms = reconstruction_loss(out.rgb, out.depth, frames.future_rgb, frames.future_depth, self.lpips,
                                    cfg.loss, out.vq.commitment_loss)
        metrics = terms.as_floats()
        with torch.no_grad():
            copy = frames.current_rgb[:, None].expand_as(frames.future_rgb)
            metrics.update({
                "psnr_rgb": float(psnr(out.rgb, frames.future_rgb)),
                "psnr_rgb_copy": float(psnr(copy, frames.future_rgb)),
                "codebook_perplexity": float(out.vq.perplexity),
                "codes_used": int(out.vq.codes_used),
                "codes_restarted": out.vq.restarted,
                "tokens_per_frame": cfg.tokens_per_frame,
            })
            if not self.training:
                b, n = copy.shape[:2]
                if b > 1:
                    # Another window's latents (half a batch away, so rarely a neighbouring step of the same
                    # episode) against this window's current frame: as good as psnr_rgb means z is ignored.
                    other = self.model.decode(features[:, 0], rgb_in, out.quantized.roll(b // 2, 0))
                    metrics["psnr_rgb_other_z"] = float(psnr(other.rgb, frames.future_rgb))
                # The perceptual term of the copy baseline, comparable with loss_lpips.
                metrics["loss_lpips_copy"] = float(self.lpips(copy.flatten(0, 1), frames.future_rgb.flatten(0, 1))
                                                   .view(b, n).mean(0).sum())
            for k in range(cfg.future):
                metrics[f"psnr_rgb_k{k + 1}"] = float(psnr(out.rgb[:, k], frames.future_rgb[:, k]))
            if out.depth is not None:
                metrics["depth_absrel"] = float(depth_absrel(out.depth, frames.future_depth))
        return LamStep(loss=terms.total, terms=terms, metrics=metrics, output=out, frames=frames)


def forward_batch(module: LamModule, batch: Mapping[str, Any]) -> LamStep:
    """Losses and metrics of one WindowDataset batch (train or eval mode as the module is)."""
    return module(batch)
