"""Data-parallel LAM training: the quantiser's EMA codebook stays identical across ranks (2 gloo CPU processes)."""

from __future__ import annotations

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from safetensors.torch import load_file, save_file
from ssm_vla.lam.config import QuantizerConfig
from ssm_vla.lam.quantizer import VectorQuantizer


def _worker(rank: int, world: int, init: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    torch.manual_seed(100 + rank)  # different batches and different restart draws on each rank
    quantizer = VectorQuantizer(QuantizerConfig(codebook_size=8, code_dim=4, ema_decay=0.5)).train()
    restarted = 0
    for step in range(10):
        # After the first batch the data moves away from the initial codes: unused codes die and are restarted.
        batch = torch.randn(32, 4) if step == 0 else 0.1 * torch.randn(32, 4) + 5.0 + rank
        restarted += quantizer(batch).restarted
    save_file({"codebook": quantizer.codebook, "ema_count": quantizer.ema_count,
               "restarted": torch.tensor(restarted)}, f"{out}/rank{rank}.safetensors")
    dist.destroy_process_group()


def test_codebooks_stay_equal_across_ranks_through_ema_updates_and_restarts(tmp_path):
    mp.spawn(_worker, args=(2, f"file://{tmp_path / 'init'}", str(tmp_path)), nprocs=2, join=True)
    a, b = (load_file(str(tmp_path / f"rank{r}.safetensors")) for r in (0, 1))
    assert torch.equal(a["codebook"], b["codebook"]) and torch.equal(a["ema_count"], b["ema_count"])
    assert int(a["restarted"]) == int(b["restarted"]) > 0  # the restart path ran, on both ranks alike
