"""Farsighted Latent Action Model (ROS-free): config, model, quantiser, losses, schedule, one-step module.

See docs/LAM.md. Quick start:

    from ssm_vla.lam import LamModule, lam_preset, forward_batch, build_optimizer, build_scheduler
    module = LamModule(lam_preset("tiny"))
    step = forward_batch(module, batch)          # a collated WindowDataset batch
    step.loss.backward()

Training, checkpoints and checks (docs/LAM.md "Training"): `resolve_run_config`, `train_lam`, `load_lam`,
`visualize`, `export_tokens`.
"""

from ssm_vla.lam.checkpoint import LamRunError, open_checkpoint
from ssm_vla.lam.config import (
    ABLATIONS,
    ARCHITECTURE_FIELDS,
    PRESETS,
    LamConfig,
    LamConfigError,
    LamError,
    architecture_mismatches,
    lam_config_from_mapping,
    lam_preset,
)
from ssm_vla.lam.losses import (
    LamLossError,
    gradient_aware_log_depth_loss,
    reconstruction_loss,
)
from ssm_vla.lam.metrics import depth_absrel, psnr
from ssm_vla.lam.model import (
    LamCheckpointError,
    LamDecoder,
    LamEncoder,
    LamInputError,
    LatentActionModel,
    encoder_attention_mask,
)
from ssm_vla.lam.module import (
    LamModule,
    LamStep,
    build_frozen_encoder,
    forward_batch,
    frames_from_batch,
)
from ssm_vla.lam.probe import (
    ProbeResult,
    action_probe_from_tokens,
    linear_probe_r2,
    token_features,
)
from ssm_vla.lam.quantizer import VectorQuantizer
from ssm_vla.training.optim import build_optimizer, build_scheduler, warmup_cosine
from ssm_vla.lam.tokens import export_tokens
from ssm_vla.lam.train import (
    LamTrainingError,
    TrainConfig,
    load_lam,
    resolve_run_config,
    train_lam,
)
from ssm_vla.lam.visualize import visualize

__all__ = [
    "ABLATIONS",
    "ARCHITECTURE_FIELDS",
    "PRESETS",
    "LamCheckpointError",
    "LamConfig",
    "LamConfigError",
    "LamDecoder",
    "LamEncoder",
    "LamError",
    "LamInputError",
    "LamLossError",
    "LamModule",
    "LamRunError",
    "LamStep",
    "LamTrainingError",
    "LatentActionModel",
    "ProbeResult",
    "TrainConfig",
    "VectorQuantizer",
    "action_probe_from_tokens",
    "architecture_mismatches",
    "build_frozen_encoder",
    "build_optimizer",
    "build_scheduler",
    "depth_absrel",
    "encoder_attention_mask",
    "export_tokens",
    "forward_batch",
    "frames_from_batch",
    "gradient_aware_log_depth_loss",
    "lam_config_from_mapping",
    "lam_preset",
    "linear_probe_r2",
    "load_lam",
    "open_checkpoint",
    "psnr",
    "reconstruction_loss",
    "resolve_run_config",
    "token_features",
    "train_lam",
    "visualize",
    "warmup_cosine",
]
