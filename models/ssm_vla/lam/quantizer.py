"""Vector quantiser of the latent actions: nearest-code lookup, straight-through gradients, a codebook that stays alive.

Choice (documented in docs/LAM.md): the codebook learns by exponential moving averages (VQ-VAE-2 / SoundStream
style) rather than by a codebook loss, with Laplace smoothing of the counts, and codes that fall out of use are
restarted from random encoder outputs of the current batch. A 32-entry codebook over a few thousand tokens per
batch collapses easily onto a handful of codes; EMA updates alone do not bring an unused code back (it never
receives an assignment, so its average never moves), the restart does. The encoder is pulled towards its codes
by the commitment loss beta * ||z_e - sg(z_q)||^2. The codebook is initialised from the first training batch.
With `normalize`, encoder outputs and codes are L2-normalised (a cosine-similarity lookup, as in ViT-VQGAN), so
codes cannot huddle in a tight cluster away from the origin where every z looks alike to the decoder.

Data parallel (torch.distributed initialised, world size > 1): each step's per-code counts and sums are
all-reduced (summed) before the EMA update, so every rank applies the update of the global batch, and the
codebook after initialisation and after a dead-code restart (rows drawn from rank 0's batch) is broadcast from
rank 0. The ranks' codebooks therefore stay identical, as DDP keeps their weights identical.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ssm_vla.lam.config import QuantizerConfig


@dataclass
class QuantizerOutput:
    quantized: torch.Tensor  # (..., D) z_q with straight-through gradients to z_e
    indices: torch.Tensor  # (...) int64 code index of each vector
    commitment_loss: torch.Tensor  # scalar, already multiplied by the commitment weight
    perplexity: torch.Tensor  # scalar: exp(entropy of this batch's code usage); 1 = one code, K = uniform
    codes_used: torch.Tensor  # scalar int: distinct codes in this batch
    restarted: int  # codes restarted by this call (training only)


def _world() -> int:
    import torch.distributed as dist

    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def _sync_from_rank0(*buffers: torch.Tensor) -> None:
    import torch.distributed as dist

    for buffer in buffers:
        dist.broadcast(buffer, src=0)


class VectorQuantizer(nn.Module):
    """z_e (..., D) -> nearest of K codes. Training mode updates the codebook (EMA) and restarts dead codes."""

    def __init__(self, config: QuantizerConfig) -> None:
        super().__init__()
        self.config = config
        k, d = config.codebook_size, config.code_dim
        # Buffers, not parameters: no optimiser touches the codebook; they are saved with the model.
        self.register_buffer("codebook", torch.randn(k, d) * 0.02)
        self.register_buffer("ema_count", torch.zeros(k))
        self.register_buffer("ema_sum", torch.zeros(k, d))
        self.register_buffer("initialised", torch.tensor(False))

    @property
    def size(self) -> int:
        return self.config.codebook_size

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """Code vectors (..., D) of code indices (...) - how predicted tokens are decoded later."""
        if indices.dtype not in (torch.int64, torch.int32, torch.int16, torch.uint8):
            raise ValueError(f"code indices must be integers, got dtype {indices.dtype}")
        if indices.numel() and (int(indices.min()) < 0 or int(indices.max()) >= self.size):
            raise ValueError(f"code indices must be in 0..{self.size - 1}, got {int(indices.min())}..{int(indices.max())}")
        return F.embedding(indices.long(), self.codebook)

    def nearest(self, flat: torch.Tensor) -> torch.Tensor:
        """Index of the nearest code (L2) of each row of flat (M, D)."""
        distances = (flat.pow(2).sum(1, keepdim=True) - 2 * flat @ self.codebook.t()
                     + self.codebook.pow(2).sum(1)[None, :])
        return distances.argmin(1)

    @torch.no_grad()
    def _initialise(self, flat: torch.Tensor) -> None:
        picks = self._norm(_sample_rows(flat, self.size))
        self.codebook.copy_(picks)
        # Start every code at a uniform share, so none looks dead before it has had a chance.
        share = flat.shape[0] / self.size
        self.ema_count.fill_(share)
        self.ema_sum.copy_(picks * share)
        self.initialised.fill_(True)
        if _world() > 1:
            self.ema_count.mul_(_world())  # the EMA counts count the global batch (see _update)
            _sync_from_rank0(self.codebook, self.ema_count, self.ema_sum)

    @torch.no_grad()
    def _update(self, flat: torch.Tensor, indices: torch.Tensor) -> int:
        cfg = self.config
        onehot = F.one_hot(indices, self.size).to(flat.dtype)
        counts, sums = onehot.sum(0), onehot.t() @ flat
        if _world() > 1:  # data parallel: the EMA follows the global batch on every rank
            import torch.distributed as dist

            dist.all_reduce(counts)
            dist.all_reduce(sums)
        self.ema_count.mul_(cfg.ema_decay).add_(counts, alpha=1 - cfg.ema_decay)
        self.ema_sum.mul_(cfg.ema_decay).add_(sums, alpha=1 - cfg.ema_decay)
        total = self.ema_count.sum()
        smoothed = (self.ema_count + cfg.ema_epsilon) / (total + self.size * cfg.ema_epsilon) * total
        self.codebook.copy_(self._norm(self.ema_sum / smoothed[:, None]))
        # Dead-code restart: a code whose share fell below threshold/K gets a random current encoder output.
        dead = self.ema_count < cfg.dead_code_threshold * total / self.size
        count = int(dead.sum())
        if count:
            picks = _sample_rows(flat, count)
            share = total / self.size
            self.codebook[dead] = self._norm(picks)
            self.ema_count[dead] = share
            self.ema_sum[dead] = picks * share
            if _world() > 1:  # `dead` is the same on every rank (global EMA); the picks are rank 0's
                _sync_from_rank0(self.codebook, self.ema_count, self.ema_sum)
        return count

    def _norm(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(x, dim=-1) if self.config.normalize else x

    def forward(self, z: torch.Tensor) -> QuantizerOutput:
        if z.shape[-1] != self.config.code_dim:
            raise ValueError(f"quantizer expects vectors of dim {self.config.code_dim}, got shape {tuple(z.shape)}")
        flat = self._norm(z.reshape(-1, z.shape[-1]))
        detached = flat.detach().float()
        if self.training and not bool(self.initialised):
            self._initialise(detached)
        indices = self.nearest(detached)
        # z_q is the code the encoder was nearest to, taken before this step's EMA update moves it.
        quantized = F.embedding(indices, self.codebook).to(z.dtype)
        restarted = self._update(detached, indices) if self.training else 0
        commitment = self.config.commitment_weight * F.mse_loss(flat, quantized.detach())
        straight_through = flat + (quantized - flat).detach()
        counts = torch.bincount(indices, minlength=self.size).float()
        probs = counts / counts.sum().clamp_min(1)
        perplexity = torch.exp(-(probs * torch.log(probs.clamp_min(1e-12))).sum())
        return QuantizerOutput(
            quantized=straight_through.reshape(z.shape), indices=indices.reshape(z.shape[:-1]),
            commitment_loss=commitment, perplexity=perplexity, codes_used=(counts > 0).sum(), restarted=restarted)


def _sample_rows(flat: torch.Tensor, count: int) -> torch.Tensor:
    """`count` random rows of flat (with replacement only if there are fewer rows than asked)."""
    n = flat.shape[0]
    if n >= count:
        rows = flat[torch.randperm(n, device=flat.device)[:count]]
    else:
        rows = flat[torch.randint(n, (count,), device=flat.device)]
    # A little noise so that restarts drawn from one repeated vector do not become identical codes.
    return rows + 1e-4 * rows.std().clamp_min(1e-3) * torch.randn_like(rows)
