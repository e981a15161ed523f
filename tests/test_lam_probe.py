"""The action probe: keyframe targets, per-group R^2, and a ridge chosen on training episodes only."""

from __future__ import annotations

import math

import pytest
import torch
from ssm_vla.action_space import column_groups, get_action_space
from ssm_vla.lam.probe import (
    action_probe_from_tokens,
    choose_ridge,
    keyframe_targets,
    linear_probe_r2,
    token_features,
)

EE_DELTA = get_action_space("ee_delta@1")


def test_linear_probe_finds_a_linear_relation_and_none_in_noise():
    g = torch.Generator().manual_seed(0)
    indices = torch.randint(0, 8, (400, 2, 2), generator=g)
    x = token_features(indices, 8)
    weights = torch.randn(x.shape[1], 3, generator=g)
    y = x @ weights
    assert linear_probe_r2(x[:300], y[:300], x[300:], y[300:]) > 0.99
    noise = torch.randn(400, 3, generator=g)
    assert linear_probe_r2(x[:300], noise[:300], x[300:], noise[300:]) < 0.1


def test_keyframe_targets_sum_deltas_and_take_absolute_columns_at_the_keyframe():
    actions = torch.arange(2 * 6 * 2, dtype=torch.float64).reshape(2, 6, 2)  # N=3, K=2, column 0 delta, 1 absolute
    out = keyframe_targets(actions, future=3, stride=2, deltas=[0])
    assert out.shape == (2, 3, 2)
    assert out[0, :, 0].tolist() == [0 + 2, 4 + 6, 8 + 10]  # summed over each interval
    assert out[0, :, 1].tolist() == [3, 7, 11]  # the value at each keyframe


def test_keyframe_targets_refuse_a_chunk_shorter_than_the_keyframes():
    with pytest.raises(ValueError, match="N\\*K|>= 9"):
        keyframe_targets(torch.zeros(4, 8, 7), future=3, stride=3, deltas=[])


def test_action_columns_split_pose_spaces_and_joint_spaces():
    assert column_groups(EE_DELTA) == {"translation": [0, 1, 2], "rotation": [3, 4, 5], "gripper": [6]}
    assert column_groups(get_action_space("joint_absolute@1")) == {"arm": [0, 1, 2, 3, 4, 5], "gripper": [6]}


def test_cross_validated_ridge_is_large_for_noise_and_small_for_a_clean_relation():
    g = torch.Generator().manual_seed(1)
    x = token_features(torch.randint(0, 16, (240, 6), generator=g), 16)
    episodes = torch.arange(240) // 20
    clean = x @ torch.randn(x.shape[1], 2, generator=g)
    noise = torch.randn(240, 2, generator=g)
    assert choose_ridge(x, clean, episodes) <= 1e-2
    assert choose_ridge(x, noise, episodes) >= 10.0


def _episodes_with_token_coded_translation(episodes: int, windows: int, seed: int):
    """Tokens that encode the xyz motion of each keyframe interval; rotation and gripper are unrelated to them."""
    g = torch.Generator().manual_seed(seed)
    tokens = torch.randint(0, 8, (episodes * windows, 3, 1), generator=g)  # N=3, one token per frame
    actions = 0.01 * torch.randn(episodes * windows, 9, 7, generator=g)
    for k in range(3):
        actions[:, 3 * k: 3 * k + 3, 0:3] += tokens[:, k, 0, None, None].double() / 3.0  # xyz motion per step
    actions[:, :, 6] = torch.randn(episodes * windows, 1, generator=g)  # gripper: noise
    return tokens, actions, torch.arange(episodes * windows) // windows


def test_probe_reports_translation_apart_from_an_unrelated_gripper():
    tokens, actions, episodes = _episodes_with_token_coded_translation(12, 30, seed=2)
    val_tokens, val_actions, _ = _episodes_with_token_coded_translation(3, 30, seed=3)
    result = action_probe_from_tokens(tokens, actions, episodes, val_tokens, val_actions, 8, EE_DELTA,
                                      future=3, stride=3)
    assert set(result.r2_groups) == {"translation", "rotation", "gripper"}
    assert result.r2_groups["translation"] > 0.9
    assert result.r2_groups["gripper"] < 0.05
    assert result.r2_groups["rotation"] < 0.05
    figures = result.figures()
    assert figures["action_probe_r2"] == pytest.approx(result.r2)
    assert figures["action_probe_r2_translation"] == pytest.approx(result.r2_groups["translation"])
    assert figures["action_probe_val_windows"] == 90 and math.isfinite(figures["action_probe_ridge"])


def test_probe_refuses_too_few_windows():
    tokens, actions, episodes = _episodes_with_token_coded_translation(2, 2, seed=4)
    with pytest.raises(ValueError, match="at least 2"):
        action_probe_from_tokens(tokens, actions, episodes, tokens[:1], actions[:1], 8, EE_DELTA, 3, 3)
