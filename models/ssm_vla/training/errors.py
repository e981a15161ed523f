"""Errors of training runs. Each model family subclasses them (LamRunError is a RunError), so the shared loop
raises the family's own class and callers can catch either."""

from __future__ import annotations

from dataclasses import dataclass

from ssm_vla.config import ConfigError


class TrainingError(ValueError):
    """Base class: every message names the run, file or step and the cause."""


class RunError(TrainingError):
    """A run directory or checkpoint that cannot be used as asked (names the path and the cause)."""


class TrainingStopped(TrainingError):
    """Training stopped (a NaN/Inf loss or gradient, ...): names the step, the cause and the last good checkpoint."""


class LossError(TrainingError, FloatingPointError):
    """A loss term came out NaN or Inf (the message names the term)."""


class TrainConfigError(TrainingError, ConfigError):
    """A run configuration that cannot be used (names the key and the constraint)."""


@dataclass(frozen=True)
class TaskErrors:
    """The exception classes the shared loop raises for one model family."""

    run: type[RunError] = RunError
    stopped: type[TrainingStopped] = TrainingStopped
    config: type[ConfigError] = TrainConfigError
