"""Batches for training runs: a resumable step sampler, evenly spread validation subsets, plain loaders."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch

from ssm_vla.config import ConfigError
from ssm_vla.training.errors import TrainConfigError


class StepBatches(torch.utils.data.Sampler):
    """Batches of window indices for optimiser steps start..total-1 of one rank.

    Epoch e is a permutation seeded by seed + e; step j of an epoch takes the j-th global batch of it and rank r
    its r-th slice. A step's batch depends only on (seed, step), so a resumed run reads exactly the batches a
    straight run would (DistributedSampler has no way to start mid-epoch).
    """

    def __init__(self, size: int, batch: int, world: int, rank: int, seed: int, start: int, total: int,
                 section: str = "optim", error: type[ConfigError] = TrainConfigError) -> None:
        self.size, self.batch, self.world, self.rank = size, batch, world, rank
        self.seed, self.start, self.total = seed, start, total
        self.per_epoch = size // (batch * world)
        if self.per_epoch < 1:
            raise error(f"{size} training windows are fewer than one global batch of {batch * world} "
                        f"({section}.optim.batch_size): lower the batch size or add episodes")

    def __len__(self) -> int:
        return max(0, self.total - self.start)

    def __iter__(self) -> Iterator[list[int]]:
        epoch, order = None, None
        for step in range(self.start, self.total):
            if step // self.per_epoch != epoch:
                epoch = step // self.per_epoch
                order = torch.randperm(self.size, generator=torch.Generator().manual_seed(self.seed + epoch))
            first = (step % self.per_epoch) * self.batch * self.world + self.rank * self.batch
            yield order[first:first + self.batch].tolist()


def spread(count: int, limit: int) -> list[int]:
    """`limit` indices spread evenly over range(count) (all of them if limit is 0 or count <= limit)."""
    if limit <= 0 or count <= limit:
        return list(range(count))
    return sorted({int(i) for i in np.linspace(0, count - 1, limit).round()})


def subset_loader(windows, indices: list[int], batch: int, workers: int = 0) -> torch.utils.data.DataLoader:
    """An ordered loader over `indices` of `windows` (validation, probes, exports)."""
    subset = torch.utils.data.Subset(windows, indices)
    # Its own generator: creating a loader must not draw from the global RNG (resume reproducibility).
    return torch.utils.data.DataLoader(subset, batch_size=batch, shuffle=False, num_workers=workers,
                                       generator=torch.Generator().manual_seed(0))
