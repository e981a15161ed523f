"""AdamW with the paper's values and the cosine schedule after a 5 % linear warm-up."""

from __future__ import annotations

import itertools

import pytest
import torch
from lam_helpers import single_thread, tiny_module
from ssm_vla.lam import build_optimizer, build_scheduler, lam_preset, warmup_cosine
from ssm_vla.lam.config import OptimConfig

pytestmark = pytest.mark.usefixtures(single_thread.__name__)


def test_warmup_rises_linearly_to_the_peak_at_five_percent_of_the_steps():
    factors = [warmup_cosine(s, 1000, 0.05) for s in range(50)]
    assert factors[0] == pytest.approx(1 / 50) and factors[49] == pytest.approx(1.0)
    assert all(b - a == pytest.approx(1 / 50) for a, b in itertools.pairwise(factors))


def test_cosine_decays_monotonically_through_one_half_to_the_floor():
    after = [warmup_cosine(s, 1000, 0.05) for s in range(50, 1001)]
    assert after[0] == pytest.approx(1.0)
    assert all(b <= a for a, b in itertools.pairwise(after))
    assert warmup_cosine(50 + 475, 1000, 0.05) == pytest.approx(0.5)  # half-way through the decay
    assert after[-1] == pytest.approx(0.0, abs=1e-12)
    assert warmup_cosine(5000, 1000, 0.05, min_lr_ratio=0.1) == pytest.approx(0.1)  # held after the end


def test_optimizer_is_adamw_with_the_papers_lr_and_weight_decay_over_trainable_parameters_only():
    module = tiny_module()
    opt = build_optimizer(module, lam_preset("paper").optim)
    group = opt.param_groups[0]
    assert isinstance(opt, torch.optim.AdamW) and group["lr"] == 1e-4 and group["weight_decay"] == 1e-5
    trainable = {id(p) for p in module.model.parameters()}
    assert {id(p) for p in group["params"]} == trainable  # frozen encoder and LPIPS are not optimised


def test_scheduler_applies_the_schedule_to_the_optimizer():
    config = OptimConfig(lr=1e-3, total_steps=100, warmup_fraction=0.1)
    param = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([param], lr=config.lr)
    sched = build_scheduler(opt, config)
    lrs = []
    for _ in range(100):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3) and lrs[99] < 1e-5
    assert max(lrs) == pytest.approx(1e-3)
