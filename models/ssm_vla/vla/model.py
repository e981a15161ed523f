"""The SSM-VLA network: one transformer over [C, V, Z, A] and the three stage heads (or the ACT-style baseline).

    model = VlaModel(vla_preset("tiny"), stats)          # stats: the dataset's normalisation (NormStats)
    states = model.trunk_states(features, language, proprio)   # one trunk pass, the mask of mask.py
    logits = model.latent_logits(states)                 # (B, N, T, codebook): stage 2
    frame = model.decode_frame(states, current_rgb)      # stage 1: RGB (B, 3, S, S) and depth (B, S, S) metres
    chunk = model.sample_actions(states, noise)          # stage 3: 10 Euler steps through the head only

Core context C, per sample: for every camera (config order) and history frame (oldest first), the frozen
encoder's feature map (optionally average-pooled) as g x g tokens with spatial, camera and time embeddings;
then one language token (the MiniLM sentence embedding, projected) and one state token (normalised proprio,
projected). Queries: V (VisualCoT), Z (N keyframes x T tokens, a keyframe embedding each), A (actions).

Stage 1's decoder reads the V states and the current frame's pixels of the vision camera (the past, as the
paper's M_vision(s_{t-H:t}, l)) and predicts the frame at t + offset as a change of the current one. Stage 3's
head is a DiT conditioned by adaLN-Zero on [MLP(time); Linear(c_t)], c_t = the A query states (with
action.head_condition "adaln+cross" its blocks also cross-attend to the c_t tokens); it predicts the
velocity of the flow (flow.py) for the whole chunk, normalised by the dataset's mean/std. The ACT-style baseline
(kind "act") reads C with one query per chunk row and regresses the normalised chunk with a linear layer.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn

from ssm_vla.state_dicts import load_checked
from ssm_vla.vla.config import VlaConfig, VlaError, architecture_mismatches
from ssm_vla.vla.flow import euler_sample, time_embedding
from ssm_vla.vla.mask import TokenLayout, attention_mask

_RESIDUAL_EPS = 1e-3  # current pixels are clamped to [eps, 1 - eps] before the logit


class VlaInputError(VlaError):
    """Inputs of the wrong shape, size, dtype or values (names the tensor, what came and what was expected)."""


class VlaCheckpointError(VlaError):
    """A checkpoint that does not fit the requested model (names the mismatching fields or keys)."""


@dataclass(frozen=True)
class NormStats:
    """Mean/std normalisation of proprio and actions, from the training split (the dataset's statistics)."""

    proprio_mean: tuple[float, ...]
    proprio_std: tuple[float, ...]
    action_mean: tuple[float, ...]
    action_std: tuple[float, ...]

    @classmethod
    def from_dataset_stats(cls, stats: Mapping) -> NormStats:
        """From dataset.json's "stats" ({"actions": {"mean", "std", ...}, "proprio": {...}})."""
        return cls(tuple(stats["proprio"]["mean"]), tuple(stats["proprio"]["std"]),
                   tuple(stats["actions"]["mean"]), tuple(stats["actions"]["std"]))

    @classmethod
    def identity(cls, proprio_dim: int, action_dim: int) -> NormStats:
        return cls((0.0,) * proprio_dim, (1.0,) * proprio_dim, (0.0,) * action_dim, (1.0,) * action_dim)

    def with_group_action_std(self, groups: Iterable[Sequence[int]]) -> NormStats:
        """The same statistics with each group of action columns scaled by one std, the RMS of its columns' stds:
        the group's total variance is unchanged, and its columns keep their relative sizes (a rotation vector stays
        a rotation vector, a column that barely moves stays small). Columns in no group keep their own std."""
        std = list(self.action_std)
        for group in groups:
            columns = list(group)
            if columns:
                rms = math.sqrt(sum(self.action_std[c] ** 2 for c in columns) / len(columns))
                for c in columns:
                    std[c] = rms
        return replace(self, action_std=tuple(std))


STD_FLOOR = 1e-6  # a column that never changed (std 0) is divided by this, not by zero


class Normalizer(nn.Module):
    """The statistics as (non-persistent) buffers: they live in the checkpoint's JSON, not its tensors."""

    def __init__(self, stats: NormStats) -> None:
        super().__init__()
        for name in ("proprio_mean", "proprio_std", "action_mean", "action_std"):
            value = torch.tensor(getattr(stats, name), dtype=torch.float32)
            if name.endswith("std"):
                value = value.clamp_min(STD_FLOOR)
            self.register_buffer(name, value, persistent=False)

    def proprio(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.proprio_mean) / self.proprio_std

    def actions(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.action_mean) / self.action_std

    def denormalize_actions(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.action_std + self.action_mean


def _embedding(*shape: int) -> nn.Parameter:
    return nn.Parameter(torch.randn(*shape) * 0.02)


def _encoder(d_model: int, heads: int, ff_dim: int, layers: int, dropout: float) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(d_model, heads, ff_dim, dropout, activation="gelu", batch_first=True,
                                       norm_first=True)
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d_model), enable_nested_tensor=False)


def token_layout(config: VlaConfig) -> TokenLayout:
    i = config.inputs
    context = len(i.cameras) * i.history * config.token_grid ** 2 + 2  # + language + proprio
    z = config.latent
    return TokenLayout(
        context=context, vision=config.vision.queries if config.uses_vision else 0,
        latent_frames=z.future if config.uses_latent else 0, latent_tokens=z.tokens_per_frame,
        action=config.action.queries)


class ContextTokens(nn.Module):
    """C: frame tokens of every camera and history step, one language token, one state token."""

    def __init__(self, config: VlaConfig) -> None:
        super().__init__()
        self.config = config
        i, d = config.inputs, config.trunk.d_model
        self.feature_norm = nn.LayerNorm(i.image_encoder.feature_dim)
        self.feature_proj = nn.Linear(i.image_encoder.feature_dim, d)
        self.spatial_pos = _embedding(config.token_grid ** 2, d)
        self.camera_emb = _embedding(len(i.cameras), d)
        self.time_emb = _embedding(i.history, d)
        self.language_proj = nn.Linear(i.language_dim, d)
        self.proprio_proj = nn.Linear(i.proprio_dim, d)
        self.type_emb = _embedding(2, d)  # language, state

    def forward(self, features: torch.Tensor, language: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """features (B, cameras, H, C, h, w); language (B, 384); proprio (B, 7) normalised -> (B, n_C, d)."""
        cfg = self.config
        b, n_cam, hist = features.shape[:3]
        grid = cfg.token_grid
        x = features.flatten(0, 2)
        if x.shape[-1] != grid:
            x = F.adaptive_avg_pool2d(x, grid)
        x = x.flatten(2).transpose(1, 2).reshape(b, n_cam, hist, grid * grid, -1)
        tokens = self.feature_proj(self.feature_norm(x))
        tokens = (tokens + self.spatial_pos[None, None, None] + self.camera_emb[None, :, None, None]
                  + self.time_emb[None, None, :, None])
        lang = self.language_proj(language)[:, None] + self.type_emb[0]
        state = self.proprio_proj(proprio)[:, None] + self.type_emb[1]
        return torch.cat([tokens.reshape(b, n_cam * hist * grid * grid, -1), lang, state], dim=1)


@dataclass
class FrameOutput:
    rgb: torch.Tensor  # (B, 3, S, S) in (0, 1)
    depth: torch.Tensor | None  # (B, S, S) metres > 0; None without depth


class FrameDecoder(nn.Module):
    """Stage 1's light decoder: V states + the current frame's pixel patches -> the frame at t + offset."""

    def __init__(self, config: VlaConfig) -> None:
        super().__init__()
        v = config.vision
        self.config = config
        g, p, d = v.size // v.patch, v.patch, v.decoder_d_model
        self.channels = 3 + (1 if v.depth else 0)
        self.pixel_proj = nn.Linear(3 * p * p, d)
        self.patch_pos = _embedding(g * g, d)
        self.query_proj = nn.Linear(config.trunk.d_model, d)
        self.query_pos = _embedding(v.queries, d)
        self.transformer = _encoder(d, v.decoder_heads, 4 * d, v.decoder_layers, 0.0)
        self.head = nn.Linear(d, self.channels * p * p)
        with torch.no_grad():  # start near "copy the frame, 1 m everywhere" (as the LAM's decoder)
            self.head.weight.normal_(0.0, 1e-3)
            self.head.bias.zero_()
            if v.depth:
                self.head.bias.view(p * p, self.channels)[:, 3] = 0.5413  # softplus(0.5413) = 1

    def forward(self, vision_states: torch.Tensor, current_rgb: torch.Tensor) -> FrameOutput:
        v = self.config.vision
        s, p = v.size, v.patch
        g = s // p
        b = current_rgb.shape[0]
        patches = current_rgb.reshape(b, 3, g, p, g, p).permute(0, 2, 4, 1, 3, 5).reshape(b, g * g, 3 * p * p)
        tokens = self.pixel_proj(patches) + self.patch_pos[None]
        queries = self.query_proj(vision_states) + self.query_pos[None]
        out = self.head(self.transformer(torch.cat([tokens, queries], dim=1))[:, : g * g])
        image = out.reshape(b, g, g, p, p, self.channels).permute(0, 5, 1, 3, 2, 4).reshape(b, self.channels, s, s)
        if v.residual:
            rgb = torch.sigmoid(torch.logit(current_rgb.clamp(_RESIDUAL_EPS, 1 - _RESIDUAL_EPS)) + image[:, :3])
        else:
            rgb = torch.sigmoid(image[:, :3])
        depth = F.softplus(image[:, 3]) + 1e-3 if v.depth else None
        return FrameOutput(rgb, depth)


class AdaLNBlock(nn.Module):
    """A DiT block: self-attention and MLP, each modulated (shift, scale) and gated by the conditioning vector.

    Attention is one fused qkv projection and scaled_dot_product_attention: the head runs 10 times per chunk at
    batch 1, where nn.MultiheadAttention's per-call overhead is most of the cost."""

    def __init__(self, d: int, heads: int, cross: bool = False) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        if cross:  # cross-attention from the chunk rows to the c_t tokens (pre-norm, residual)
            self.cross_norm = nn.LayerNorm(d, eps=1e-6)
            self.cross_q = nn.Linear(d, d)
            self.cross_kv = nn.Linear(d, 2 * d)
            self.cross_proj = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(approximate="tanh"), nn.Linear(4 * d, d))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 6 * d))
        nn.init.zeros_(self.modulation[1].weight)  # adaLN-Zero: every block starts as the identity
        nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(cond)[:, None].chunk(6, dim=-1)
        b, n, d = x.shape
        split = d // self.heads
        h = self.norm1(x) * (1 + scale1) + shift1
        q, k, v = self.qkv(h).view(b, n, 3, self.heads, split).permute(2, 0, 3, 1, 4)
        attended = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d)
        x = x + gate1 * self.proj(attended)
        if memory is not None:
            m = memory.shape[1]
            q = self.cross_q(self.cross_norm(x)).view(b, n, self.heads, split).transpose(1, 2)
            k, v = self.cross_kv(memory).view(b, m, 2, self.heads, split).permute(2, 0, 3, 1, 4)
            x = x + self.cross_proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d))
        h = self.norm2(x) * (1 + scale2) + shift2
        return x + gate2 * self.mlp(h)


class FlowHead(nn.Module):
    """V_theta(x_t, t, c_t): the velocity of the flow for a whole (horizon, dim) chunk."""

    def __init__(self, config: VlaConfig, action_dim: int) -> None:
        super().__init__()
        a, d = config.action, config.action.head_d_model
        self.d = d
        self.in_proj = nn.Linear(action_dim, d)
        self.row_pos = _embedding(a.horizon, d)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.cond_proj = nn.Linear(a.queries * config.trunk.d_model, d)
        self.cross = a.head_condition == "adaln+cross"
        if self.cross:
            self.token_proj = nn.Linear(config.trunk.d_model, d)
            self.token_pos = _embedding(a.queries, d)
        self.blocks = nn.ModuleList(AdaLNBlock(d, a.head_heads, self.cross) for _ in range(a.head_layers))
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.out = nn.Linear(d, action_dim)
        for layer in (self.final_modulation[1], self.out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def condition(self, action_states: torch.Tensor) -> torch.Tensor:
        """What the head reads of c_t, computed once per chunk and reused by every Euler step: (B, 1, d), the
        adaLN vector, followed with "adaln+cross" by the Q_A projected c_t tokens the blocks cross-attend to."""
        vector = self.cond_proj(action_states.flatten(1))[:, None]
        if not self.cross:
            return vector
        return torch.cat([vector, self.token_proj(action_states) + self.token_pos[None]], dim=1)

    def forward(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        cond = condition[:, 0] + self.time_mlp(time_embedding(t, self.d))
        memory = condition[:, 1:] if self.cross else None
        h = self.in_proj(x) + self.row_pos[None]
        for block in self.blocks:
            h = block(h, cond, memory)
        shift, scale = self.final_modulation(cond)[:, None].chunk(2, dim=-1)
        return self.out(self.final_norm(h) * (1 + scale) + shift)


@dataclass
class TrunkStates:
    vision: torch.Tensor | None  # (B, Q_V, d)
    latent: torch.Tensor | None  # (B, N, T, d)
    action: torch.Tensor  # (B, Q_A, d)


class VlaModel(nn.Module):
    """The trainable SSM-VLA (frozen image/language encoders and LPIPS live outside it, see module.py)."""

    def __init__(self, config: VlaConfig, stats: NormStats, action_dim: int = 7) -> None:
        super().__init__()
        self.config = config
        self.action_dim = action_dim
        if len(stats.action_mean) != action_dim or len(stats.proprio_mean) != config.inputs.proprio_dim:
            raise VlaInputError(f"normalisation statistics for {len(stats.proprio_mean)} proprio and "
                                f"{len(stats.action_mean)} action columns; the model takes "
                                f"{config.inputs.proprio_dim} and {action_dim}")
        self.layout = token_layout(config)
        t, d = config.trunk, config.trunk.d_model
        self.normalizer = Normalizer(stats)
        self.context = ContextTokens(config)
        if config.uses_vision:
            self.vision_queries = _embedding(config.vision.queries, d)
            self.frame_decoder = FrameDecoder(config)
        if config.uses_latent:
            z = config.latent
            self.latent_queries = _embedding(z.tokens_per_frame, d)
            self.keyframe_emb = _embedding(z.future, d)
            self.latent_head = nn.Linear(d, z.codebook_size)
        self.action_queries = _embedding(config.action.queries, d)
        self.trunk = _encoder(d, t.heads, t.ff_dim, t.layers, t.dropout)
        if config.action.head == "flow":
            self.flow_head = FlowHead(config, action_dim)
        else:
            self.regression_head = nn.Linear(d, action_dim)
        self.register_buffer("mask", attention_mask(self.layout, config.attention), persistent=False)

    # ------------------------------------------------------------------------------------------ the trunk

    def queries(self, batch: int) -> torch.Tensor:
        parts = []
        if self.config.uses_vision:
            parts.append(self.vision_queries)
        if self.config.uses_latent:
            z = self.config.latent
            parts.append((self.keyframe_emb[:, None] + self.latent_queries[None]).reshape(
                z.future * z.tokens_per_frame, -1))
        parts.append(self.action_queries)
        return torch.cat(parts).expand(batch, -1, -1)

    def sequence(self, features: torch.Tensor, language: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        """The trunk's input (B, L, d); proprio is raw (normalised here)."""
        context = self.context(features, language, self.normalizer.proprio(proprio))
        return torch.cat([context, self.queries(context.shape[0])], dim=1)

    def trunk_states(self, features: torch.Tensor, language: torch.Tensor, proprio: torch.Tensor) -> TrunkStates:
        out = self.trunk(self.sequence(features, language, proprio), mask=self.mask)
        lay = self.layout
        vision = out[:, lay.slice("vision")] if self.config.uses_vision else None
        latent = None
        if self.config.uses_latent:
            latent = out[:, lay.slice("latent")].reshape(out.shape[0], lay.latent_frames, lay.latent_tokens, -1)
        return TrunkStates(vision, latent, out[:, lay.slice("action")])

    # ------------------------------------------------------------------------------------------ the stages

    def latent_logits(self, states: TrunkStates) -> torch.Tensor:
        """Stage 2: (B, N, T, codebook_size) logits over the F-LAM's codes."""
        if states.latent is None:
            raise VlaInputError("this model has no latent plan (latent.enabled is false)")
        return self.latent_head(states.latent)

    def decode_frame(self, states: TrunkStates, current_rgb: torch.Tensor) -> FrameOutput:
        """Stage 1: the predicted frame from the V states and the current frame (B, 3, S, S) in [0, 1]."""
        if states.vision is None:
            raise VlaInputError("this model has no VisualCoT stage (vision.enabled is false)")
        return self.frame_decoder(states.vision, current_rgb)

    def velocity(self, x: torch.Tensor, t: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        return self.flow_head(x, t, condition)

    def sample_actions(self, states: TrunkStates, noise: torch.Tensor | None = None,
                       steps: int | None = None) -> torch.Tensor:
        """Stage 3: the normalised chunk (B, horizon, dim); the trunk is not run again."""
        if self.config.action.head == "regression":
            return self.regression_head(states.action)
        condition = self.flow_head.condition(states.action)
        if noise is None:
            noise = torch.randn(states.action.shape[0], self.config.action.horizon, self.action_dim,
                                device=condition.device)
        return euler_sample(lambda x, t: self.flow_head(x, t, condition), noise,
                            steps or self.config.action.denoise_steps)

    # ------------------------------------------------------------------------------------------ checkpoints

    def load_checkpoint_state(self, state: Mapping[str, torch.Tensor], saved_config: VlaConfig | None = None,
                              where: str = "checkpoint") -> None:
        """Load strictly; with saved_config, first check it describes this model (every mismatch named)."""
        mismatches = architecture_mismatches(saved_config, self.config) if saved_config is not None else []
        load_checked(self, state, mismatches, VlaCheckpointError, where)


def trainable_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def check_features(features: torch.Tensor, config: VlaConfig, what: str) -> None:
    """Raise VlaInputError unless features is float (B, cameras, H, C, g, g) for this config."""
    i = config.inputs
    g = config.feature_grid
    expected = (len(i.cameras), i.history, i.image_encoder.feature_dim, g, g)
    if not isinstance(features, torch.Tensor) or features.ndim != 6 or tuple(features.shape[1:]) != expected:
        raise VlaInputError(f"{what}: expected (B, {', '.join(map(str, expected))}) = (batch, cameras {list(i.cameras)}, "
                            f"history, channels, grid, grid) at {i.image_size} px, got "
                            f"{tuple(getattr(features, 'shape', ())) or type(features).__name__}")
    if not features.dtype.is_floating_point:
        raise VlaInputError(f"{what}: expected float features, got {features.dtype}")


def check_finite(values: Sequence[tuple[str, torch.Tensor]]) -> None:
    bad = [name for name, value in values if not bool(torch.isfinite(value).all())]
    if bad:
        raise VlaInputError(f"non-finite input(s): {', '.join(bad)}")
