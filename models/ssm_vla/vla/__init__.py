"""SSM-VLA (ROS-free): one transformer with three stages, VisualCoT -> farsighted latent plan -> flow-matching
chunk, its training, its baseline and the inference API. See docs/VLA.md.

    from ssm_vla.vla import Policy, vla_preset, resolve_run_config, train_vla
    vla, train = resolve_run_config("tiny", steps=3000)
    train_vla(vla, train, data="datasets/ABC", lam="runs/lam-tiny", run_dir="runs/vla-tiny")
    policy = Policy.load("runs/vla-tiny")
"""

from ssm_vla.vla.config import (
    ABLATIONS,
    ARCHITECTURE_FIELDS,
    PRESETS,
    VlaConfig,
    VlaConfigError,
    VlaError,
    architecture_mismatches,
    vla_config_from_mapping,
    vla_preset,
)
from ssm_vla.vla.depth import DepthAlignmentError, align_depth, pseudo_depth
from ssm_vla.vla.flow import euler_sample, interpolate, sample_time
from ssm_vla.vla.mask import TokenLayout, attention_mask
from ssm_vla.vla.model import NormStats, VlaCheckpointError, VlaInputError, VlaModel, token_layout
from ssm_vla.vla.module import VlaModule, VlaStep
from ssm_vla.vla.policy import Frame, Policy, PolicyInputError, PolicyResult, load_vla
from ssm_vla.vla.spec import DeploymentMismatchError, DeploymentSpec
from ssm_vla.vla.train import VlaTrainingError, resolve_run_config, train_vla

__all__ = [
    "ABLATIONS", "ARCHITECTURE_FIELDS", "PRESETS", "DeploymentMismatchError", "DeploymentSpec",
    "DepthAlignmentError", "Frame", "NormStats", "Policy", "PolicyInputError", "PolicyResult", "TokenLayout",
    "VlaCheckpointError", "VlaConfig", "VlaConfigError", "VlaError", "VlaInputError", "VlaModel", "VlaModule",
    "VlaStep", "VlaTrainingError", "align_depth", "architecture_mismatches", "attention_mask", "euler_sample",
    "interpolate", "load_vla", "pseudo_depth", "resolve_run_config", "sample_time", "token_layout", "train_vla",
    "vla_config_from_mapping", "vla_preset",
]
