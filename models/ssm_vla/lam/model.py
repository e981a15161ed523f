"""The Farsighted Latent Action Model: spatio-temporal encoder, vector quantiser, spatial decoder.

Encoder Psi_ST. Input: frozen-encoder feature maps of the current frame and N future keyframes,
(B, N+1, C, h, w). Each cell becomes a d_model token plus a spatial and a temporal position embedding; after
them come N latent action queries of tokens_per_frame (T) tokens each. One token sequence, one
torch.nn.TransformerEncoder, with a block mask (`encoder_attention_mask`) that makes time causal:

    frame j's tokens      attend to the tokens of frames 0..j           (never to a query)
    query k's T tokens    attend to the tokens of frames 0..k and to the T tokens of query k

so z'_{t+k} = Psi_ST({v_{t+i}}_{i=0..k}, q_k) as in the paper: nothing of frames after k reaches latent k, in any
layer. Each query token is projected to the code dimension and quantised (VectorQuantizer): z_{t+k} is T codes.

Decoder Psi_S. Input: only the current frame (its feature map, and its pixels patch-embedded) and one quantised
latent z_{t+k} (T code vectors); full attention over the current frame's tokens and the T latent tokens; each
frame token is unpatchified by a linear head into its pixel patch: 3 RGB channels (sigmoid) and, with depth
supervision, 1 depth channel in metres (softplus). Its forward signature has no place for a future frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ssm_vla.config import ConfigError
from ssm_vla.lam.config import (
    LamConfig,
    LamError,
    architecture_mismatches,
    lam_config_from_mapping,
)
from ssm_vla.lam.quantizer import QuantizerOutput, VectorQuantizer
from ssm_vla.state_dicts import load_checked


_RESIDUAL_EPS = 1e-3  # current pixels are clamped to [eps, 1 - eps] before the logit (|logit| <= 6.9)


class LamInputError(LamError):
    """Inputs of the wrong shape, size, dtype or layout (names the tensor, what came and what was expected)."""


class LamCheckpointError(LamError):
    """A checkpoint that does not fit the requested model (names the mismatching config fields or keys)."""


def encoder_attention_mask(frames: int, spatial: int, queries: int, tokens: int) -> torch.Tensor:
    """Boolean (L, L) mask, True = may NOT attend, for `frames` frames of `spatial` tokens, then `queries`
    latent queries (query k = 1..queries reads frames 0..k) of `tokens` tokens each. L = frames*spatial + queries*tokens.
    """
    frame_time = torch.arange(frames).repeat_interleave(spatial)  # time index of each frame token
    query_of = torch.arange(1, queries + 1).repeat_interleave(tokens)  # latent index k of each query token
    n_frame, n_query = frame_time.numel(), query_of.numel()
    allowed = torch.zeros(n_frame + n_query, n_frame + n_query, dtype=torch.bool)
    allowed[:n_frame, :n_frame] = frame_time[None, :] <= frame_time[:, None]
    allowed[n_frame:, :n_frame] = frame_time[None, :] <= query_of[:, None]
    allowed[n_frame:, n_frame:] = query_of[None, :] == query_of[:, None]
    return ~allowed


def _transformer(config: LamConfig, layers: int) -> nn.TransformerEncoder:
    t = config.transformer
    layer = nn.TransformerEncoderLayer(t.d_model, t.heads, t.ff_dim, t.dropout, activation="gelu",
                                       batch_first=True, norm_first=True)
    # Pre-norm layers leave the residual stream un-normalised: the final LayerNorm closes it.
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(t.d_model), enable_nested_tensor=False)


def _embedding(*shape: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(*shape) * 0.02)


def check_features(features: torch.Tensor, config: LamConfig, frames: int, what: str) -> None:
    """Raise LamInputError unless features is (B, frames, C, g, g) with the config's C and grid."""
    c, g = config.image_encoder.feature_dim, config.feature_grid
    expected = f"(B, {frames}, {c}, {g}, {g})" if frames else f"(B, {c}, {g}, {g})"
    rank = 5 if frames else 4
    if not isinstance(features, torch.Tensor) or features.ndim != rank:
        raise LamInputError(f"{what}: expected {expected}, got {getattr(features, 'shape', type(features).__name__)}")
    shape = tuple(features.shape)
    tail = shape[1:] if frames else (None,) + shape[1:]
    if frames and tail[0] != frames:
        raise LamInputError(f"{what}: expected {frames} frames (the current one and N={frames - 1} keyframes), "
                            f"got {tail[0]} in shape {shape}")
    if tail[1] != c:
        raise LamInputError(f"{what}: expected {c} feature channels ({config.image_encoder.name}), got shape {shape}")
    if tail[2:] != (g, g):
        raise LamInputError(
            f"{what}: expected a {g}x{g} feature grid ({config.image_size} px / {config.image_encoder.feature_stride} px "
            f"stride), got {tail[2]}x{tail[3]}: encode frames at {config.image_size} px")
    if not features.dtype.is_floating_point:
        raise LamInputError(f"{what}: expected float features, got dtype {features.dtype}")


def check_rgb(rgb: torch.Tensor, config: LamConfig, what: str) -> None:
    """Raise LamInputError unless rgb is float (B, 3, S, S) with S = image_size."""
    s = config.image_size
    if not isinstance(rgb, torch.Tensor) or rgb.ndim != 4:
        raise LamInputError(f"{what}: expected float RGB (B, 3, {s}, {s}), got "
                            f"{getattr(rgb, 'shape', type(rgb).__name__)}")
    if rgb.shape[1] != 3:
        hint = " (channels-last? permute(0, 3, 1, 2))" if rgb.shape[-1] == 3 else ""
        raise LamInputError(f"{what}: expected 3 RGB channels in dim 1, got shape {tuple(rgb.shape)}{hint}")
    if tuple(rgb.shape[-2:]) != (s, s):
        raise LamInputError(f"{what}: expected {s}x{s} images (LamConfig.image_size), got "
                            f"{rgb.shape[-2]}x{rgb.shape[-1]}")
    if not rgb.dtype.is_floating_point:
        raise LamInputError(f"{what}: expected float RGB in [0, 1], got dtype {rgb.dtype}")


class LamEncoder(nn.Module):
    """Psi_ST: (B, N+1, C, h, w) features -> continuous latents (B, N, T, code_dim)."""

    def __init__(self, config: LamConfig) -> None:
        super().__init__()
        self.config = config
        t = config.transformer
        spatial = config.feature_grid ** 2
        self.input_norm = nn.LayerNorm(config.image_encoder.feature_dim)
        self.input_proj = nn.Linear(config.image_encoder.feature_dim, t.d_model)
        if t.encoder_frame_difference:
            self.difference_norm = nn.LayerNorm(config.image_encoder.feature_dim)
            self.difference_proj = nn.Linear(config.image_encoder.feature_dim, t.d_model)
        self.spatial_pos = _embedding(spatial, t.d_model)
        self.temporal_pos = _embedding(config.frames, t.d_model)
        self.queries = _embedding(config.future, config.tokens_per_frame, t.d_model)  # q_1..q_N, T tokens each
        self.transformer = _transformer(config, t.encoder_layers)
        self.to_code = nn.Linear(t.d_model, config.quantizer.code_dim)
        self.register_buffer("mask", encoder_attention_mask(config.frames, spatial, config.future,
                                                            config.tokens_per_frame), persistent=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        check_features(features, cfg, cfg.frames, "LAM encoder features")
        b, f, _, h, w = features.shape
        frames = features.flatten(3).transpose(2, 3)  # (B, F, S, C)
        tokens = self.input_proj(self.input_norm(frames))  # (B, F, S, d)
        if cfg.transformer.encoder_frame_difference:
            tokens = tokens + self.difference_proj(self.difference_norm(frames - frames[:, :1]))
        tokens = tokens + self.spatial_pos[None, None] + self.temporal_pos[None, :, None]
        queries = self.queries.expand(b, -1, -1, -1).reshape(b, cfg.future * cfg.tokens_per_frame, -1)
        sequence = torch.cat([tokens.reshape(b, f * h * w, -1), queries], dim=1)
        out = self.transformer(sequence, mask=self.mask)
        latents = self.to_code(out[:, f * h * w:])
        return latents.reshape(b, cfg.future, cfg.tokens_per_frame, -1)


@dataclass
class DecoderOutput:
    rgb: torch.Tensor  # (B, 3, S, S) in (0, 1)
    depth: torch.Tensor | None  # (B, S, S) metres > 0; None without depth supervision


class LamDecoder(nn.Module):
    """Psi_S: the current frame and ONE quantised latent -> RGB (and depth) of frame t+k.

    forward(current_features (B, C, h, w), current_rgb (B, 3, S, S) float [0, 1] or None, latent (B, T, code_dim)).
    There is no argument for a target or an intermediate frame: the decoder cannot see one.
    """

    def __init__(self, config: LamConfig) -> None:
        super().__init__()
        self.config = config
        t, p, g = config.transformer, config.decoder_patch, config.decoder_grid
        self.out_channels = 3 + (1 if config.depth_supervision else 0)
        self.feature_norm = nn.LayerNorm(config.image_encoder.feature_dim)
        self.feature_proj = nn.Linear(config.image_encoder.feature_dim, t.d_model)
        self.pixel_proj = nn.Linear(3 * p * p, t.d_model) if t.decoder_pixel_input else None
        self.spatial_pos = _embedding(g * g, t.d_model)
        self.latent_proj = nn.Linear(config.quantizer.code_dim, t.d_model)
        self.latent_pos = _embedding(config.tokens_per_frame, t.d_model)
        self.latent_add = (nn.Linear(config.tokens_per_frame * config.quantizer.code_dim, t.d_model)
                           if t.decoder_latent_add else None)
        self.transformer = _transformer(config, t.decoder_layers)
        self.head = nn.Linear(t.d_model, self.out_channels * p * p)  # "unpatchify": token -> its pixel patch
        with torch.no_grad():
            # Start from a nearly flat prediction (mid-grey, 1 m: softplus(0.5413) = 1) rather than from noise,
            # which LPIPS scores far worse than a flat image. Not exactly zero: gradients reach the layers below
            # from the first step (Adam rescales the small ones).
            self.head.weight.normal_(0.0, 1e-3)
            self.head.bias.zero_()
            if config.depth_supervision:
                self.head.bias.view(p * p, self.out_channels)[:, 3] = 0.5413

    def forward(self, current_features: torch.Tensor, current_rgb: torch.Tensor | None,
                latent: torch.Tensor) -> DecoderOutput:
        cfg = self.config
        p, g, s = cfg.decoder_patch, cfg.decoder_grid, cfg.image_size
        check_features(current_features, cfg, 0, "LAM decoder current-frame features")
        if latent.ndim != 3 or latent.shape[1:] != (cfg.tokens_per_frame, cfg.quantizer.code_dim):
            raise LamInputError(f"LAM decoder latent: expected (B, {cfg.tokens_per_frame}, {cfg.quantizer.code_dim}) "
                                f"(one quantised z_(t+k)), got {tuple(latent.shape)}")
        b = current_features.shape[0]
        feats = current_features
        if feats.shape[-1] != g:  # feature cells coarser than the decoder's patches: spread them over the grid
            feats = F.interpolate(feats, size=(g, g), mode="bilinear", align_corners=False)
        tokens = self.feature_proj(self.feature_norm(feats.flatten(2).transpose(1, 2)))
        if self.pixel_proj is not None:
            if current_rgb is None:
                raise LamInputError("LAM decoder: transformer.decoder_pixel_input is on, so it needs current_rgb")
            check_rgb(current_rgb, cfg, "LAM decoder current_rgb")
            patches = current_rgb.reshape(b, 3, g, p, g, p).permute(0, 2, 4, 1, 3, 5).reshape(b, g * g, 3 * p * p)
            tokens = tokens + self.pixel_proj(patches)
        tokens = tokens + self.spatial_pos[None]
        if self.latent_add is not None:
            tokens = tokens + self.latent_add(latent.flatten(1))[:, None]
        sequence = torch.cat([tokens, self.latent_proj(latent) + self.latent_pos[None]], dim=1)
        out = self.head(self.transformer(sequence)[:, : g * g])  # (B, g*g, p*p*C)
        image = out.reshape(b, g, g, p, p, self.out_channels).permute(0, 5, 1, 3, 2, 4).reshape(
            b, self.out_channels, s, s)
        if cfg.transformer.decoder_residual:  # a change of s_t in logit space: head = 0 copies the current frame
            base = torch.logit(current_rgb.clamp(_RESIDUAL_EPS, 1.0 - _RESIDUAL_EPS))
            rgb = torch.sigmoid(base + image[:, :3])
        else:
            rgb = torch.sigmoid(image[:, :3])
        depth = F.softplus(image[:, 3]) + 1e-3 if cfg.depth_supervision else None
        return DecoderOutput(rgb=rgb, depth=depth)


@dataclass
class LamOutput:
    latents: torch.Tensor  # (B, N, T, D) continuous z'
    quantized: torch.Tensor  # (B, N, T, D) z (straight-through)
    indices: torch.Tensor  # (B, N, T) code indices: the latent action tokens
    vq: QuantizerOutput
    rgb: torch.Tensor  # (B, N, 3, S, S) predicted s^rgb_{t+k}
    depth: torch.Tensor | None  # (B, N, S, S) predicted s^depth_{t+k}, metres


class LatentActionModel(nn.Module):
    """The trainable Farsighted-LAM (frozen image encoder and LPIPS live outside it, see module.py)."""

    def __init__(self, config: LamConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = LamEncoder(config)
        self.quantizer = VectorQuantizer(config.quantizer)
        self.decoder = LamDecoder(config)

    def encode(self, features: torch.Tensor) -> QuantizerOutput:
        """Features (B, N+1, C, h, w) -> quantised latent actions; .indices (B, N, T) are the tokens."""
        return self.quantizer(self.encoder(features))

    def decode(self, current_features: torch.Tensor, current_rgb: torch.Tensor | None,
               latents: torch.Tensor) -> DecoderOutput:
        """Decode each of n latents (B, n, T, D) against the same current frame: rgb (B, n, 3, S, S)."""
        b, n = latents.shape[:2]
        rep = current_features.repeat_interleave(n, dim=0)
        rgb = current_rgb.repeat_interleave(n, dim=0) if current_rgb is not None else None
        out = self.decoder(rep, rgb, latents.reshape(b * n, *latents.shape[2:]))
        s = self.config.image_size
        return DecoderOutput(rgb=out.rgb.reshape(b, n, 3, s, s),
                             depth=None if out.depth is None else out.depth.reshape(b, n, s, s))

    def decode_tokens(self, current_features: torch.Tensor, current_rgb: torch.Tensor | None,
                      indices: torch.Tensor) -> DecoderOutput:
        """Decode discrete tokens (B, n, T) (e.g. predicted by the VLA) against the current frame."""
        return self.decode(current_features, current_rgb, self.quantizer.lookup(indices))

    def forward(self, features: torch.Tensor, current_rgb: torch.Tensor | None) -> LamOutput:
        latents = self.encoder(features)
        vq = self.quantizer(latents)
        out = self.decode(features[:, 0], current_rgb, vq.quantized)
        return LamOutput(latents=latents, quantized=vq.quantized, indices=vq.indices, vq=vq,
                         rgb=out.rgb, depth=out.depth)

    def load_checkpoint_state(self, state: Mapping[str, torch.Tensor],
                              saved_config: LamConfig | Mapping | None = None, where: str = "checkpoint") -> None:
        """Load `state` (a state dict) strictly. With saved_config (the checkpoint's LamConfig or its JSON
        mapping), first check that it describes this model; every mismatch is named in one LamCheckpointError.
        """
        mismatches: list[str] = []
        if saved_config is not None:
            if not isinstance(saved_config, LamConfig):
                try:
                    saved_config = lam_config_from_mapping(saved_config, where=f"{where} config")
                except ConfigError as exc:
                    raise LamCheckpointError(f"{where}: its config cannot be read: {exc}") from None
            mismatches = architecture_mismatches(saved_config, self.config)
        load_checked(self, state, mismatches, LamCheckpointError, where)
