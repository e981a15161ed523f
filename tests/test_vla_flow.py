"""Flow matching: the sign of the velocity, the sampler, the time distribution, the embedding."""

from __future__ import annotations

import torch
from ssm_vla.vla import euler_sample, interpolate, sample_time
from ssm_vla.vla.flow import time_embedding


def test_the_target_velocity_is_the_derivative_of_the_path_towards_noise():
    actions, noise = torch.randn(2, 10, 7), torch.randn(2, 10, 7)
    t, h = torch.tensor([0.3, 0.7]), 1e-3
    x_t, u = interpolate(actions, noise, t)
    x_later, _ = interpolate(actions, noise, t + h)
    assert torch.allclose((x_later - x_t) / h, u, atol=1e-3)
    assert torch.allclose(u, noise - actions)  # the paper's target eps - a
    assert torch.allclose(interpolate(actions, noise, torch.ones(2))[0], noise)
    assert torch.allclose(interpolate(actions, noise, torch.zeros(2))[0], actions)


def test_with_the_exact_straight_path_velocity_the_sampler_lands_on_the_target():
    target, noise = torch.randn(3, 10, 7), torch.randn(3, 10, 7)
    # The straight path through x_t that ends at `target`: its velocity is (x_t - target) / t.
    out = euler_sample(lambda x, t: (x - target) / t.view(-1, 1, 1), noise, steps=10)
    assert torch.allclose(out, target, atol=1e-5)


def test_a_velocity_of_the_wrong_sign_walks_away_from_the_target():
    target, noise = torch.zeros(1, 10, 7), torch.ones(1, 10, 7)
    out = euler_sample(lambda x, t: -(x - target) / t.view(-1, 1, 1), noise, steps=10)
    assert float(out.abs().min()) > 1.0


def test_flow_times_favour_noise_and_stay_inside_the_unit_interval():
    torch.manual_seed(0)
    t = sample_time(20000, (1.5, 1.0))
    assert float(t.min()) >= 0.001 and float(t.max()) <= 1.0
    assert abs(float(t.mean()) - (0.6 * 0.999 + 0.001)) < 0.01  # Beta(1.5, 1) has mean 0.6


def test_the_time_embedding_tells_times_apart():
    e = time_embedding(torch.tensor([0.0, 0.5, 1.0]), 64)
    assert e.shape == (3, 64) and not torch.allclose(e[0], e[1]) and not torch.allclose(e[1], e[2])
