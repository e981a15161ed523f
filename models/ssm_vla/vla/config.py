"""VlaConfig: everything that defines an SSM-VLA policy (or the ACT-style baseline), its losses and optimiser.

Load from a mapping or YAML with `ssm_vla.config.from_mapping(VlaConfig, data)`, or start from a named preset:

    vla_preset("tiny")                         # CPU-sized: 64 px EfficientNet-Lite0 tokens, d 192 x 6 trunk
    vla_preset("paper")                        # DINOv2 ViT-B/14-reg tokens, d 384 x 24 trunk (Seer's size)
    vla_preset("baseline_act")                 # ACT-style L1 chunk regressor on the same tokens, no stages 1-2
    vla_preset("tiny", ABLATIONS["no_lam"])    # the paper's ablations: no_lam, lam_one_frame, causal, no_depth

Paper values (Implementation Details, The Overall VLA Policy): AdamW lr 1e-3, weight decay 1e-4, cosine with
5 % warm-up, lambda_vision 0.1, lambda_latent 0.01, 10 denoising steps, N = 3 keyframes x 4 tokens of a
32-code F-LAM codebook; the vision loss is the LAM's reconstruction loss (lambda_lpips 1, lambda_d 0.01).
The paper gives no sizes, history length or query counts: those defaults are ours (docs/VLA.md), following
Seer (ssm_vla's closest public code) where it has one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ssm_vla.config import ConfigError, field_mismatches, from_mapping, to_mapping
from ssm_vla.encoders.spec import FrozenEncoderConfig
from ssm_vla.training.optim import OptimConfig, optim_problems
from ssm_vla.training.run_config import merge

KINDS = ("ssm_vla", "act")
ATTENTIONS = ("synergistic", "causal")
DEPTH_TARGETS = ("sensor", "pseudo")
ACTION_NORMALIZATIONS = ("per_column", "per_group")


class VlaError(ValueError):
    """Base class of SSM-VLA errors; every message names the file, field or tensor and the cause."""


class VlaConfigError(VlaError, ConfigError):
    """A VlaConfig whose values cannot build a model (names the field and the constraint)."""


def _efficientnet() -> FrozenEncoderConfig:
    return FrozenEncoderConfig("efficientnet_lite0", {"feature_level": "stride16"}, 112, 16)


@dataclass(frozen=True)
class InputConfig:
    """The core context C: what the policy reads at step t."""

    cameras: tuple[str, ...] = ("scene", "wrist")  # the scene (static) camera and the wrist camera
    history: int = 2  # H frames per camera, t-H+1 .. t (Seer uses a history too; the paper's s_{t-H:t})
    image_size: int = 64  # frames are resized to this square size before the frozen encoder
    image_encoder: FrozenEncoderConfig = field(default_factory=_efficientnet)
    # Average-pool the encoder's feature grid to pool_grid x pool_grid tokens per camera frame (0: keep the grid)
    pool_grid: int = 0
    language_encoder: str = "minilm_l6"  # one token: the sentence embedding (all-MiniLM-L6-v2, 384-d)
    language_dim: int = 384
    proprio_dim: int = 7  # joint1..joint6 rad, gripper opening m (the dataset's proprio), one token


@dataclass(frozen=True)
class TrunkConfig:
    """The one transformer over [C, V, Z, A] with the synergistic block mask (mask.py)."""

    d_model: int = 192
    heads: int = 6
    layers: int = 6
    ff_dim: int = 768
    dropout: float = 0.0


@dataclass(frozen=True)
class VisionConfig:
    """Stage 1, VisualCoT: learned queries V that read C only; a light decoder paints the frame at t + offset."""

    enabled: bool = True
    camera: str = "scene"
    queries: int = 16
    # Steps ahead of t of the predicted frame. 3 = the first keyframe t+K of the F-LAM (K = 3), so the VisualCoT
    # frame is the dataset's next keyframe; the paper writes s_{t+1} (one frame ahead on CALVIN).
    offset: int = 3
    size: int = 64  # side of the predicted frame (px)
    patch: int = 8  # the decoder paints patch x patch pixels per token
    decoder_d_model: int = 128
    decoder_layers: int = 2
    decoder_heads: int = 4
    # The decoder reads the current frame's pixels and predicts a change of them (sigmoid(logit(s_t) + head)), so
    # at initialisation it copies s_t and the queries only have to say what moves (the LAM's decoder_residual).
    residual: bool = True
    depth: bool = True  # also predict metric depth; False: the paper's "w/o Depth" ablation
    # "sensor": the dataset's metric depth; "pseudo": a monocular estimate aligned to sparse metric points by
    # closed-form least squares (depth.py, the paper's recipe for data without sensor depth)
    depth_target: str = "sensor"


@dataclass(frozen=True)
class LatentConfig:
    """Stage 2, the farsighted latent plan: N x T queries, causal across keyframes, each a distribution over the
    frozen F-LAM's codebook. Must agree with the LAM whose tokens are the targets (checked by name)."""

    enabled: bool = True
    future: int = 3  # N keyframes
    stride: int = 3  # K steps between keyframes
    tokens_per_frame: int = 4  # T
    codebook_size: int = 32


@dataclass(frozen=True)
class ActionConfig:
    """Stage 3: action queries read C, V and all of Z; their states c_t condition the chunk head."""

    queries: int = 4  # action query tokens (their states are c_t); the ACT baseline uses one per chunk row
    horizon: int = 10  # rows of a chunk
    # "flow": the paper's DiT flow-matching head; "regression": one linear row per query (the ACT baseline)
    head: str = "flow"
    head_d_model: int = 128
    # 2 blocks: at batch 1 the head's cost is per-call overhead, paid 10 times a chunk (docs/BENCHMARKS.md)
    head_layers: int = 2
    head_heads: int = 4
    # How the flow head reads c_t: "adaln" (one vector, adaLN-Zero), or "adaln+cross" (also cross-attention
    # from the chunk rows to the Q_A c_t tokens in every block)
    head_condition: str = "adaln"
    denoise_steps: int = 10  # Euler steps at inference, through the head only
    # Flow time t ~ Beta(a, b) * 0.999 + 0.001, t = 1 pure noise (openpi's sampling, favouring noisy times)
    time_beta: tuple[float, float] = (1.5, 1.0)
    # How the chunk's columns are scaled for the loss: "per_column" (the paper's plain mean/std of each column), or
    # "per_group" (one std per physical quantity: translation, rotation, joints, gripper). Per column, a column that
    # barely moves is blown up to unit variance; in ee_delta@1 drx and dry are mostly jitter of the measured tool
    # orientation (docs/VLA.md "Two of the seven columns are noise").
    normalization: str = "per_column"


@dataclass(frozen=True)
class VlaLossConfig:
    """L = L_action + lambda_latent L_latent + lambda_vision L_vision; L_vision is the LAM's reconstruction loss."""

    lambda_latent: float = 0.01
    lambda_vision: float = 0.1
    lambda_rgb: float = 1.0
    lambda_lpips: float = 1.0
    lambda_depth: float = 0.01
    lpips_net: str = "alex"


def _vla_optim() -> OptimConfig:
    return OptimConfig(lr=1e-3, weight_decay=1e-4, total_steps=2400, batch_size=32, grad_clip_norm=1.0)


@dataclass(frozen=True)
class VlaConfig:
    """An SSM-VLA (kind "ssm_vla") or the ACT-style baseline (kind "act", no V, no Z, an L1 regression head)."""

    kind: str = "ssm_vla"
    # "synergistic": the paper's block mask; "causal": its "Causal Atten." ablation, token-level causal over the
    # same sequence [C, V, Z, A]
    attention: str = "synergistic"
    inputs: InputConfig = field(default_factory=InputConfig)
    trunk: TrunkConfig = field(default_factory=TrunkConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    latent: LatentConfig = field(default_factory=LatentConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    loss: VlaLossConfig = field(default_factory=VlaLossConfig)
    optim: OptimConfig = field(default_factory=_vla_optim)

    def __post_init__(self) -> None:
        i, t, v, z, a = self.inputs, self.trunk, self.vision, self.latent, self.action
        if self.kind not in KINDS:
            raise VlaConfigError(f"VlaConfig.kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.attention not in ATTENTIONS:
            raise VlaConfigError(f"VlaConfig.attention must be one of {', '.join(ATTENTIONS)}, got {self.attention!r}")
        positive = {
            "inputs.history": i.history, "inputs.image_size": i.image_size, "inputs.language_dim": i.language_dim,
            "inputs.proprio_dim": i.proprio_dim, "inputs.image_encoder.feature_dim": i.image_encoder.feature_dim,
            "inputs.image_encoder.feature_stride": i.image_encoder.feature_stride,
            "trunk.d_model": t.d_model, "trunk.heads": t.heads, "trunk.layers": t.layers, "trunk.ff_dim": t.ff_dim,
            "vision.queries": v.queries, "vision.offset": v.offset, "vision.size": v.size, "vision.patch": v.patch,
            "vision.decoder_d_model": v.decoder_d_model, "vision.decoder_layers": v.decoder_layers,
            "vision.decoder_heads": v.decoder_heads, "latent.future": z.future, "latent.stride": z.stride,
            "latent.tokens_per_frame": z.tokens_per_frame, "latent.codebook_size": z.codebook_size,
            "action.queries": a.queries, "action.horizon": a.horizon, "action.head_d_model": a.head_d_model,
            "action.head_layers": a.head_layers, "action.head_heads": a.head_heads,
            "action.denoise_steps": a.denoise_steps, "optim.total_steps": self.optim.total_steps,
            "optim.batch_size": self.optim.batch_size,
        }
        for name, value in positive.items():
            if value < 1:
                raise VlaConfigError(f"VlaConfig.{name} must be >= 1, got {value}")
        if not i.cameras or len(set(i.cameras)) != len(i.cameras):
            raise VlaConfigError(f"inputs.cameras must name at least one camera, each once, got {list(i.cameras)}")
        if i.image_size % i.image_encoder.feature_stride:
            raise VlaConfigError(f"inputs.image_size {i.image_size} is not a multiple of the encoder's "
                                 f"{i.image_encoder.feature_stride} px stride ({i.image_encoder.name})")
        if i.pool_grid < 0 or i.pool_grid > self.feature_grid:
            raise VlaConfigError(f"inputs.pool_grid must be in 0..{self.feature_grid} (the encoder's grid at "
                                 f"{i.image_size} px), got {i.pool_grid}")
        if t.d_model % t.heads:
            raise VlaConfigError(f"trunk.d_model {t.d_model} is not divisible by trunk.heads {t.heads}")
        if v.decoder_d_model % v.decoder_heads or a.head_d_model % a.head_heads:
            raise VlaConfigError("vision.decoder_d_model must be divisible by vision.decoder_heads, and "
                                 "action.head_d_model by action.head_heads")
        if not 0.0 <= t.dropout < 1.0:
            raise VlaConfigError(f"trunk.dropout must be in [0, 1), got {t.dropout}")
        if a.head_condition not in ("adaln", "adaln+cross"):
            raise VlaConfigError(f"action.head_condition must be 'adaln' or 'adaln+cross', got {a.head_condition!r}")
        if a.normalization not in ACTION_NORMALIZATIONS:
            raise VlaConfigError(f"action.normalization must be one of {', '.join(ACTION_NORMALIZATIONS)}, got "
                                 f"{a.normalization!r}")
        if a.head not in ("flow", "regression"):
            raise VlaConfigError(f"action.head must be 'flow' or 'regression', got {a.head!r}")
        if v.depth_target not in DEPTH_TARGETS:
            raise VlaConfigError(f"vision.depth_target must be one of {', '.join(DEPTH_TARGETS)}, got "
                                 f"{v.depth_target!r}")
        if self.kind == "act":
            if v.enabled or z.enabled or a.head != "regression":
                raise VlaConfigError("kind 'act' (the baseline) has no VisualCoT and no latent plan and regresses the "
                                     "chunk: vision.enabled and latent.enabled false, action.head 'regression'")
            if a.queries != a.horizon:
                raise VlaConfigError(f"kind 'act' has one action query per chunk row: action.queries "
                                     f"{a.queries} must equal action.horizon {a.horizon}")
        elif a.head != "flow":
            raise VlaConfigError("kind 'ssm_vla' generates the chunk by flow matching: action.head must be 'flow'")
        if v.enabled:
            if v.camera not in i.cameras:
                raise VlaConfigError(f"vision.camera {v.camera!r} is not among inputs.cameras {list(i.cameras)}")
            if v.size % v.patch:
                raise VlaConfigError(f"vision.size {v.size} is not a multiple of vision.patch {v.patch}")
            if v.size < 32:
                raise VlaConfigError(f"vision.size must be >= 32 (LPIPS needs 32x32), got {v.size}")
        if a.time_beta[0] <= 0 or a.time_beta[1] <= 0:
            raise VlaConfigError(f"action.time_beta must be two positive numbers, got {list(a.time_beta)}")
        loss = self.loss
        for name in ("lambda_latent", "lambda_vision", "lambda_rgb", "lambda_lpips", "lambda_depth"):
            if getattr(loss, name) < 0:
                raise VlaConfigError(f"loss.{name} must be >= 0, got {getattr(loss, name)}")
        if loss.lpips_net not in ("alex", "vgg"):
            raise VlaConfigError(f"loss.lpips_net must be 'alex' or 'vgg', got {loss.lpips_net!r}")
        for problem in optim_problems(self.optim):
            raise VlaConfigError(problem)

    @property
    def feature_grid(self) -> int:
        """Side of the frozen encoder's feature map at inputs.image_size."""
        return self.inputs.image_size // self.inputs.image_encoder.feature_stride

    @property
    def token_grid(self) -> int:
        """Side of the token grid per camera frame (after pooling)."""
        return self.inputs.pool_grid or self.feature_grid

    @property
    def uses_vision(self) -> bool:
        return self.vision.enabled

    @property
    def uses_latent(self) -> bool:
        return self.latent.enabled

    @property
    def predicts_depth(self) -> bool:
        return self.vision.enabled and self.vision.depth


# Fields that shape the trainable weights: a checkpoint must agree on them to load.
ARCHITECTURE_FIELDS: tuple[str, ...] = (
    "kind", "inputs.cameras", "inputs.history", "inputs.image_size", "inputs.image_encoder.name",
    "inputs.image_encoder.feature_dim", "inputs.image_encoder.feature_stride", "inputs.pool_grid",
    "inputs.language_encoder", "inputs.language_dim", "inputs.proprio_dim",
    "trunk.d_model", "trunk.heads", "trunk.layers", "trunk.ff_dim",
    "vision.enabled", "vision.camera", "vision.queries", "vision.size", "vision.patch", "vision.decoder_d_model",
    "vision.decoder_layers", "vision.decoder_heads", "vision.residual", "vision.depth",
    "latent.enabled", "latent.future", "latent.tokens_per_frame", "latent.codebook_size",
    "action.queries", "action.horizon", "action.head", "action.head_d_model", "action.head_layers",
    "action.head_heads", "action.head_condition",
)

PRESETS: dict[str, dict[str, Any]] = {
    # Trains on 2 CPU cores in about an hour (docs/VLA.md): EfficientNet-Lite0 stride-16 features of 64 px
    # frames (the F-LAM tiny preset's, so the two share one feature cache), 4x4 tokens per camera frame, H = 2,
    # 2 cameras: 64 context tokens + language + state; 16 V, 12 Z and 4 A queries.
    "tiny": {},
    # The paper's encoder (DINOv2 ViT-B/14 with registers, weights from a file) and Seer's trunk size; a GPU
    # configuration (about 1 sample/s on CPU).
    "paper": {
        "inputs": {"image_size": 224, "pool_grid": 8,
                   "image_encoder": {"name": "dinov2_vitb14_reg", "options": {}, "feature_dim": 768,
                                     "feature_stride": 14}},
        "trunk": {"d_model": 384, "heads": 12, "layers": 24, "ff_dim": 1536},
        "vision": {"size": 112, "patch": 14, "decoder_d_model": 256, "decoder_heads": 8},
        "action": {"head_d_model": 256, "head_layers": 4, "head_heads": 8},
        "optim": {"batch_size": 64},
    },
    # ACT-style baseline: the same frozen tokens and trunk, one query per chunk row, an L1 regression head.
    "baseline_act": {
        "kind": "act",
        "vision": {"enabled": False},
        "latent": {"enabled": False},
        "action": {"head": "regression", "queries": 10},
    },
}

ABLATIONS: dict[str, dict[str, Any]] = {
    "no_lam": {"latent": {"enabled": False}},  # "w/o LAM": no Z queries, no latent loss
    "lam_one_frame": {"latent": {"future": 1}},  # "LAM (1-frame)": targets from a LAM trained with N = 1
    "causal": {"attention": "causal"},  # "Causal Atten."
    "no_depth": {"vision": {"depth": False}},  # "w/o Depth"
}


def vla_preset(name: str, overrides: Mapping[str, Any] | None = None) -> VlaConfig:
    """The preset `name` with nested `overrides` applied (validated like a YAML file)."""
    if name not in PRESETS:
        raise VlaConfigError(f"unknown VLA preset {name!r}; known: {', '.join(PRESETS)}")
    data = merge(to_mapping(VlaConfig()), PRESETS[name])
    return vla_config_from_mapping(merge(data, overrides or {}), where=f"VLA preset {name}")


def vla_config_from_mapping(data: Mapping[str, Any], where: str = "VLA config") -> VlaConfig:
    try:
        return from_mapping(VlaConfig, data, where=where)
    except VlaConfigError:
        raise
    except ConfigError as exc:
        raise VlaConfigError(str(exc)) from None


def architecture_mismatches(saved: VlaConfig, requested: VlaConfig) -> list[str]:
    """'field: checkpoint X, requested Y' for every architecture field on which two configs differ."""
    return field_mismatches(saved, requested, ARCHITECTURE_FIELDS)
