"""LamConfig: presets with the paper's values, YAML round trip, ablations, and errors that name the field."""

from __future__ import annotations

import pytest
import yaml
from ssm_vla.config import ConfigError, load_yaml, to_mapping
from ssm_vla.lam import (
    ABLATIONS,
    LamConfig,
    LamConfigError,
    architecture_mismatches,
    lam_config_from_mapping,
    lam_preset,
)


def test_paper_preset_has_the_papers_values():
    cfg = lam_preset("paper")
    assert cfg.image_encoder.name == "dinov2_vitb14_reg" and cfg.image_encoder.feature_dim == 768
    assert cfg.future == 3 and cfg.tokens_per_frame == 4 and cfg.quantizer.codebook_size == 32
    assert (cfg.loss.lambda_rgb, cfg.loss.lambda_lpips, cfg.loss.lambda_depth) == (1.0, 1.0, 0.01)
    assert (cfg.optim.lr, cfg.optim.weight_decay, cfg.optim.warmup_fraction) == (1e-4, 1e-5, 0.05)
    assert cfg.loss.lpips_net == "alex" and cfg.depth_supervision and cfg.cameras == ("scene",)


def test_paper_preset_works_at_196_px_the_multiple_of_14_nearest_200():
    cfg = lam_preset("paper")
    assert cfg.image_size == 196 and cfg.feature_grid == 14 and cfg.decoder_grid == 14


def test_tiny_preset_is_small_enough_for_a_cpu():
    cfg = lam_preset("tiny")
    assert cfg.image_size == 64 and cfg.image_encoder.name == "efficientnet_lite0"
    assert cfg.feature_grid == 4 and cfg.decoder_grid == 8
    assert cfg.transformer.d_model <= 128 and cfg.transformer.encoder_layers <= 2


def test_config_round_trips_through_yaml(tmp_path):
    cfg = lam_preset("tiny", {"future": 2, "quantizer": {"codebook_size": 16}})
    path = tmp_path / "lam.yaml"
    path.write_text(yaml.safe_dump(to_mapping(cfg)))
    assert load_yaml(LamConfig, path) == cfg


def test_ablation_switches_set_one_future_frame_and_no_depth():
    assert lam_preset("paper", ABLATIONS["one_frame"]).future == 1
    assert lam_preset("paper", ABLATIONS["no_depth"]).depth_supervision is False


def test_unknown_key_in_a_mapping_is_named():
    with pytest.raises(ConfigError, match="transformer.*unknown key.*d_modle"):
        lam_config_from_mapping({"transformer": {"d_modle": 64}})


def test_image_size_that_is_no_multiple_of_the_patch_says_which_sizes_would_do():
    with pytest.raises(LamConfigError, match="image_size 200 is not a multiple of the encoder's 14 px.*196 or 210"):
        lam_preset("paper", {"image_size": 200})


@pytest.mark.parametrize("overrides, field", [
    ({"future": 0}, "future"),
    ({"transformer": {"d_model": 100, "heads": 8}}, "d_model 100 is not divisible"),
    ({"quantizer": {"ema_decay": 1.0}}, "ema_decay"),
    ({"loss": {"lambda_depth": -1.0}}, "lambda_depth"),
])
def test_impossible_values_are_refused_naming_the_field(overrides, field):
    with pytest.raises(LamConfigError, match=field):
        lam_preset("tiny", overrides)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(LamConfigError, match="unknown LAM preset 'huge'; known: tiny, paper"):
        lam_preset("huge")


def test_architecture_mismatches_name_each_differing_field_and_ignore_training_settings():
    a = lam_preset("tiny")
    b = lam_preset("tiny", {"transformer": {"d_model": 128}, "quantizer": {"codebook_size": 16},
                            "optim": {"lr": 1.0}, "loss": {"lambda_depth": 1.0}})
    assert architecture_mismatches(a, b) == ["transformer.d_model: checkpoint 96, requested 128",
                                             "quantizer.codebook_size: checkpoint 32, requested 16"]
