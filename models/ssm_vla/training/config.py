"""TrainConfig: how the shared training loop runs (what it trains, and with which optimiser, is the family's)."""

from __future__ import annotations

from dataclasses import dataclass

from ssm_vla.training.errors import TrainConfigError


@dataclass(frozen=True)
class TrainConfig:
    """Validation, checkpoints, seeding and threads of a run. Families extend it with their own checks' settings."""

    val_every: int = 100  # steps between validations (and curve updates); the last step always validates
    val_batches: int = 8  # batches of validation windows, spread evenly over the val split; 0 = all windows
    checkpoint_every: int = 200  # steps between checkpoints; the last step always writes one
    keep_checkpoints: int = 3  # newest checkpoints kept (0 = all)
    seed: int = 0  # model initialisation, data order, and every random draw of the step
    num_workers: int = 0  # DataLoader worker processes (0: load in the training process, best on 2 cores)
    threads: int = 0  # torch intra-op threads per process; 0 = torch's default
    feature_cache: bool = True  # encode every frame once with the frozen encoder (dataset/features/...)

    def __post_init__(self) -> None:
        for name in ("val_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise TrainConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("val_batches", "keep_checkpoints", "num_workers", "threads"):
            if getattr(self, name) < 0:
                raise TrainConfigError(f"train.{name} must be >= 0, got {getattr(self, name)}")
