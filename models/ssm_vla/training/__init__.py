"""The training infrastructure every model family shares (ROS-free): run configs, the step sampler, data
parallel set-up, AdamW with warm-up + cosine, atomic resumable checkpoints, metrics and the loop itself.

A family (ssm_vla.lam, ssm_vla.vla) describes itself as a TrainingTask (loop.py) and calls run_training.
"""

from ssm_vla.training.checkpoint import CHECKPOINTS, LAST, Checkpoint, open_checkpoint, write_checkpoint
from ssm_vla.training.config import TrainConfig
from ssm_vla.training.errors import LossError, RunError, TaskErrors, TrainConfigError, TrainingError, TrainingStopped
from ssm_vla.training.loop import FinalContext, TrainingTask, TrainResult, check_run_dir, run_training
from ssm_vla.training.optim import OptimConfig, build_optimizer, build_scheduler, warmup_cosine

__all__ = [
    "CHECKPOINTS", "LAST", "Checkpoint", "FinalContext", "LossError", "OptimConfig", "RunError", "TaskErrors",
    "TrainConfig", "TrainConfigError", "TrainResult", "TrainingError", "TrainingStopped", "TrainingTask",
    "build_optimizer", "build_scheduler", "check_run_dir", "open_checkpoint", "run_training", "warmup_cosine",
    "write_checkpoint",
]
