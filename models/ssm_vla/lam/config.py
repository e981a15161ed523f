"""LamConfig: everything that defines a Farsighted-LAM, its losses and its optimiser, as typed dataclasses.

Load from a mapping or YAML with `ssm_vla.config.from_mapping(LamConfig, data)` / `load_yaml(LamConfig, path)`
(unknown keys and wrong types raise, naming the key), or start from a named preset:

    lam_preset("tiny")                                # CPU-sized: 64 px, EfficientNet-Lite0, 2-layer transformers
    lam_preset("paper")                               # DINOv2 ViT-B/14-reg at 196 px, N = 3, 4 tokens x 32 codes
    lam_preset("paper", ABLATIONS["one_frame"])       # the paper's "LAM (1-frame)": N = 1
    lam_preset("paper", {"depth_supervision": False}) # the paper's "w/o Depth"

Paper values (Implementation Details): codebook of 32 entries, 4 tokens per frame, N = 3 future keyframes on
CALVIN (2 on real data), lambda_lpips = lambda_rgb = 1, lambda_d = 0.01, AdamW lr 1e-4 / weight decay 1e-5,
cosine schedule with 5 % linear warm-up, batch 256. The paper gives no transformer sizes, code dimension or
keyframe stride: those defaults are ours (see docs/LAM.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ssm_vla.config import ConfigError, field_mismatches, from_mapping, to_mapping
from ssm_vla.encoders.spec import FrozenEncoderConfig
from ssm_vla.training.optim import OptimConfig, optim_problems
from ssm_vla.training.run_config import merge


class LamError(ValueError):
    """Base class of Farsighted-LAM errors; every message names the cause."""


class LamConfigError(LamError, ConfigError):
    """A LamConfig whose values cannot build a model (names the field and the constraint)."""


@dataclass(frozen=True)
class TransformerConfig:
    """Sizes of the spatio-temporal encoder Psi_ST and the spatial decoder Psi_S (not given by the paper)."""

    d_model: int = 512
    heads: int = 8
    encoder_layers: int = 8
    decoder_layers: int = 8
    ff_dim: int = 2048
    dropout: float = 0.0
    # Pixel patch of the decoder's token grid; None = feature_stride (one decoder token per feature cell).
    decoder_patch: int | None = None
    # The decoder sees the current frame s_t^rgb as pixels (patch-embedded) beside its frozen features:
    # Psi_S(s_t^rgb, z_{t+k}) in the paper. Without pixels it can only paint what the frozen features keep.
    decoder_pixel_input: bool = True
    # The decoder predicts a change of the current frame instead of a new image: RGB = sigmoid(logit(s_t^rgb) +
    # head), so at initialisation (head ~ 0) it copies s_t and z only has to explain what moves. Needs the pixels.
    decoder_residual: bool = False
    # Besides the T latent tokens in its sequence, add a projection of z_(t+k) (its T codes concatenated) to
    # every frame token: the latent reaches each output patch directly instead of only through attention to
    # 4 of g*g+4 tokens, so early in training the decoder cannot simply learn to ignore it.
    decoder_latent_add: bool = False
    # Each frame token of the encoder also gets a projection of v_(t+i) - v_t (its change from the current
    # frame; zero for the current frame): what moved is then an input, not something 2 layers must learn to
    # compute. Query k still sees only frames 0..k (v_t is one of them).
    encoder_frame_difference: bool = False


@dataclass(frozen=True)
class QuantizerConfig:
    """Vector quantiser: EMA codebook with Laplace smoothing, dead-code restarts, commitment loss."""

    codebook_size: int = 32
    code_dim: int = 32
    commitment_weight: float = 0.25  # beta of VQ-VAE; the codebook itself learns by EMA, not by gradient
    ema_decay: float = 0.99
    ema_epsilon: float = 1e-5  # Laplace smoothing of the EMA counts
    # A code whose EMA share of assignments falls below dead_code_threshold / codebook_size (i.e. below 3 %
    # of a uniform share) is restarted from a random encoder output of the current batch.
    dead_code_threshold: float = 0.03
    # L2-normalise encoder outputs and codes (cosine-similarity lookup, as ViT-VQGAN): the codes cannot sit in a
    # tight cluster far from the origin, where every z looks the same to the decoder.
    normalize: bool = False


@dataclass(frozen=True)
class LossConfig:
    """L_rec = sum_k lambda_rgb * (L2 + lambda_lpips * LPIPS) + lambda_d * L_depth, plus the commitment loss."""

    lambda_rgb: float = 1.0
    lambda_lpips: float = 1.0
    lambda_depth: float = 0.01
    lpips_net: str = "alex"


@dataclass(frozen=True)
class LamConfig:
    """A Farsighted-LAM: N future keyframes at stride K, encoded with the current frame into N latent actions."""

    # The static scene camera, as the paper's LAM uses CALVIN's static camera. With several cameras each
    # camera's window is one more sample of the same model (stacked along the batch).
    cameras: tuple[str, ...] = ("scene",)
    image_size: int = 196  # square, a multiple of feature_stride; 196 = 14 DINOv2 patches (the issue asks ~200)
    resize_frames: bool = True  # resize square frames of another size (e.g. the dataset's 224) to image_size
    future: int = 3  # N keyframes t+K .. t+NK
    stride: int = 3  # K, in control steps (the WindowSpec the LAM is trained on)
    tokens_per_frame: int = 4  # discrete codes per latent action z_{t+k}
    depth_supervision: bool = True  # False: the paper's "w/o Depth" (no depth head, no depth loss)
    image_encoder: FrozenEncoderConfig = field(default_factory=FrozenEncoderConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    quantizer: QuantizerConfig = field(default_factory=QuantizerConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)

    def __post_init__(self) -> None:
        t, q, e = self.transformer, self.quantizer, self.image_encoder
        positive = {
            "future": self.future, "stride": self.stride, "tokens_per_frame": self.tokens_per_frame,
            "image_size": self.image_size, "image_encoder.feature_dim": e.feature_dim,
            "image_encoder.feature_stride": e.feature_stride, "transformer.d_model": t.d_model,
            "transformer.heads": t.heads, "transformer.encoder_layers": t.encoder_layers,
            "transformer.decoder_layers": t.decoder_layers, "transformer.ff_dim": t.ff_dim,
            "quantizer.codebook_size": q.codebook_size, "quantizer.code_dim": q.code_dim,
            "optim.total_steps": self.optim.total_steps, "optim.batch_size": self.optim.batch_size,
        }
        for name, value in positive.items():
            if value < 1:
                raise LamConfigError(f"LamConfig.{name} must be >= 1, got {value}")
        if not self.cameras:
            raise LamConfigError("LamConfig.cameras must name at least one camera")
        if self.image_size % e.feature_stride:
            raise LamConfigError(
                f"LamConfig.image_size {self.image_size} is not a multiple of the encoder's {e.feature_stride} px "
                f"stride ({e.name}); e.g. {self.image_size // e.feature_stride * e.feature_stride} or "
                f"{(self.image_size // e.feature_stride + 1) * e.feature_stride}")
        if self.image_size % self.decoder_patch:
            raise LamConfigError(f"LamConfig.image_size {self.image_size} is not a multiple of "
                                 f"transformer.decoder_patch {self.decoder_patch}")
        if self.image_size < 32:
            raise LamConfigError(f"LamConfig.image_size must be >= 32 (LPIPS needs 32x32), got {self.image_size}")
        if t.d_model % t.heads:
            raise LamConfigError(f"transformer.d_model {t.d_model} is not divisible by transformer.heads {t.heads}")
        if t.decoder_residual and not t.decoder_pixel_input:
            raise LamConfigError("transformer.decoder_residual needs transformer.decoder_pixel_input (it adds the "
                                 "prediction to the current frame's pixels)")
        if not 0.0 <= t.dropout < 1.0:
            raise LamConfigError(f"transformer.dropout must be in [0, 1), got {t.dropout}")
        if not 0.0 < q.ema_decay < 1.0:
            raise LamConfigError(f"quantizer.ema_decay must be in (0, 1), got {q.ema_decay}")
        if q.ema_epsilon <= 0 or q.commitment_weight < 0 or q.dead_code_threshold < 0:
            raise LamConfigError("quantizer.ema_epsilon must be > 0, commitment_weight and dead_code_threshold >= 0")
        for name in ("lambda_rgb", "lambda_lpips", "lambda_depth"):
            if getattr(self.loss, name) < 0:
                raise LamConfigError(f"loss.{name} must be >= 0, got {getattr(self.loss, name)}")
        if self.loss.lpips_net not in ("alex", "vgg"):
            raise LamConfigError(f"loss.lpips_net must be 'alex' or 'vgg', got {self.loss.lpips_net!r}")
        for problem in optim_problems(self.optim):
            raise LamConfigError(problem)

    @property
    def decoder_patch(self) -> int:
        return self.transformer.decoder_patch or self.image_encoder.feature_stride

    @property
    def feature_grid(self) -> int:
        """Side of the frozen encoder's feature map at image_size (the encoder's tokens per side)."""
        return self.image_size // self.image_encoder.feature_stride

    @property
    def decoder_grid(self) -> int:
        """Side of the decoder's token grid."""
        return self.image_size // self.decoder_patch

    @property
    def frames(self) -> int:
        """Frames the encoder reads: the current one and N keyframes."""
        return self.future + 1


# Fields that shape the trainable weights. A checkpoint must agree on these to load; losses, optimiser,
# cameras and encoder options (a weights path) may differ between training and use.
ARCHITECTURE_FIELDS: tuple[str, ...] = (
    "image_size", "future", "tokens_per_frame", "depth_supervision",
    "image_encoder.name", "image_encoder.feature_dim", "image_encoder.feature_stride",
    "transformer.d_model", "transformer.heads", "transformer.encoder_layers", "transformer.decoder_layers",
    "transformer.ff_dim", "transformer.decoder_patch", "transformer.decoder_pixel_input", "transformer.decoder_residual",
    "transformer.decoder_latent_add", "transformer.encoder_frame_difference",
    "quantizer.codebook_size", "quantizer.code_dim", "quantizer.normalize",
)

PRESETS: dict[str, dict[str, Any]] = {
    # Trains on one CPU core in about 20 minutes (2400 steps): 64 px frames, EfficientNet-Lite0 stride-16
    # features (4x4 cells), an 8x8 decoder grid so the reconstruction is not limited to 16 px blocks. In runs
    # that short, a plain LAM learns a decoder that ignores z (docs/LAM.md "The tiny preset"): the encoder gets
    # frame differences, the decoder predicts a change of s_t and gets z at every token, codes are normalised,
    # and the commitment weight is small next to our mean-reduced reconstruction loss.
    "tiny": {
        "image_size": 64,
        "image_encoder": {"name": "efficientnet_lite0", "options": {"feature_level": "stride16"},
                          "feature_dim": 112, "feature_stride": 16},
        "transformer": {"d_model": 96, "heads": 4, "encoder_layers": 2, "decoder_layers": 2, "ff_dim": 192,
                        "decoder_patch": 8, "decoder_residual": True, "decoder_latent_add": True,
                        "encoder_frame_difference": True},
        # ema_decay 0.9: short runs, dead codes restart within ~35 steps
        "quantizer": {"code_dim": 16, "ema_decay": 0.9, "normalize": True, "commitment_weight": 0.01},
        "optim": {"lr": 1e-3, "total_steps": 2400, "batch_size": 16},
    },
    # DINOv2 ViT-B/14-reg features at 196 px (14x14 patches), N = 3, 4 tokens per frame, 32 codes.
    "paper": {},
}

ABLATIONS: dict[str, dict[str, Any]] = {
    "one_frame": {"future": 1},  # "LAM (1-frame)": one future keyframe instead of three
    "no_depth": {"depth_supervision": False},  # "w/o Depth": RGB reconstruction only
}


def lam_preset(name: str, overrides: Mapping[str, Any] | None = None) -> LamConfig:
    """The preset `name` ("tiny" or "paper") with nested `overrides` applied (validated like a YAML file)."""
    if name not in PRESETS:
        raise LamConfigError(f"unknown LAM preset {name!r}; known: {', '.join(PRESETS)}")
    data = merge(to_mapping(LamConfig()), PRESETS[name])
    return from_mapping(LamConfig, merge(data, overrides or {}), where=f"LAM preset {name}")


def lam_config_from_mapping(data: Mapping[str, Any], where: str = "LAM config") -> LamConfig:
    """A LamConfig from a plain mapping (a YAML file or a checkpoint's JSON)."""
    return from_mapping(LamConfig, data, where=where)


def architecture_mismatches(saved: LamConfig, requested: LamConfig) -> list[str]:
    """'field: checkpoint X, requested Y' for every architecture field on which two configs differ."""
    return field_mismatches(saved, requested, ARCHITECTURE_FIELDS)

