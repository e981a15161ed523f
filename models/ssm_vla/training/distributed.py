"""Data parallel training from torchrun's environment (gloo on CPU, nccl on CUDA), or a single process."""

from __future__ import annotations

import inspect
import os
from dataclasses import dataclass, field

import torch


@dataclass
class Dist:
    world: int = 1
    rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            torch.distributed.barrier()

    def any(self, flag: bool) -> bool:
        """True on every rank if `flag` is True on any rank."""
        if self.world == 1:
            return flag
        value = torch.tensor([1.0 if flag else 0.0], device=self.device)
        torch.distributed.all_reduce(value, op=torch.distributed.ReduceOp.MAX)
        return bool(value.item() > 0)


def init_distributed(device: str | None = None) -> Dist:
    """torch.distributed from torchrun's environment (WORLD_SIZE, RANK, LOCAL_RANK); a single process otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() if device is None else device.startswith("cuda")
    if world > 1:
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if cuda else "gloo")
        rank = torch.distributed.get_rank()
    else:
        rank = 0
    if cuda:
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device(device or "cpu")
    return Dist(world, rank, dev)


def data_parallel(module: torch.nn.Module, dist: Dist, sync_buffers: bool) -> torch.nn.Module:
    """`module` wrapped in DistributedDataParallel (itself when there is one process).

    sync_buffers False: buffers are broadcast once at construction, not before every forward (the LAM's
    quantiser keeps its codebooks equal with its own all-reduce of the EMA statistics).
    """
    if dist.world == 1:
        return module
    ddp = torch.nn.parallel.DistributedDataParallel
    options = {}
    if not sync_buffers:
        options = ({"forward_sync_buffers": False} if "forward_sync_buffers" in inspect.signature(ddp.__init__).parameters
                   else {"broadcast_buffers": False})
    return ddp(module, device_ids=[dist.device.index] if dist.device.type == "cuda" else None, **options)
