"""Frozen image encoders: the offline EfficientNet-Lite0 default and DINOv2 loaded from weights files."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import save_file
from ssm_vla.encoders import EncoderError, WeightsNotFoundError, build_image_encoder
from ssm_vla.encoders.dinov2 import build_backbone


@pytest.fixture(scope="module")
def effnet():
    return build_image_encoder()  # no name: the offline default


@pytest.fixture(scope="module")
def vits_weights(tmp_path_factory):
    """A randomly initialised ViT-S/14-reg backbone, written as a .pth state dict."""
    torch.manual_seed(0)
    backbone = build_backbone("dinov2_vits14_reg")
    # Layer scale starts at 1.0; random values make a mis-mapped layer-scale key change the output.
    for name, p in backbone.named_parameters():
        if "lambda1" in name or "token" in name:
            p.data.normal_()
    path = tmp_path_factory.mktemp("dino") / "vits14_reg.pth"
    torch.save(backbone.state_dict(), path)
    return path, backbone.eval()


def _reference_patches(backbone, images: torch.Tensor) -> torch.Tensor:
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    with torch.no_grad():
        tokens = backbone(pixel_values=(images - mean) / std).last_hidden_state
    return tokens[:, 5:]


def test_default_encoder_is_efficientnet_lite0_with_a_stride16_112_channel_map(effnet):
    images = torch.randint(0, 256, (2, 3, 128, 160), dtype=torch.uint8)
    out = effnet.encode(images)
    assert effnet.name == "efficientnet_lite0"
    assert out.shape == (2, 112, 8, 10) and out.dtype == torch.float32
    assert effnet.feature_dim == 112 and effnet.grid(128, 160) == (8, 10)


def test_efficientnet_stride32_level_gives_the_last_block_320_channels():
    enc = build_image_encoder("efficientnet_lite0", feature_level="stride32")
    assert enc.encode(torch.rand(1, 3, 64, 96)).shape == (1, 320, 2, 3)


def test_uint8_and_unit_float_inputs_give_the_same_features(effnet):
    images = torch.randint(0, 256, (1, 3, 64, 64), dtype=torch.uint8)
    assert torch.allclose(effnet.encode(images), effnet.encode(images.float() / 255), atol=1e-5)


def test_encoder_is_frozen_and_stays_in_eval_mode(effnet):
    parent = torch.nn.Sequential(effnet)
    parent.train()
    assert not effnet.training and not any(m.training for m in effnet.modules())
    assert not any(p.requires_grad for p in effnet.parameters())
    assert not effnet.encode(torch.rand(1, 3, 64, 64)).requires_grad


def test_packaged_imagenet_weights_are_loaded_not_random(effnet):
    # A fresh build gives identical features: the weights come from the package, not from an init.
    other = build_image_encoder("efficientnet_lite0")
    images = torch.rand(1, 3, 64, 64)
    assert torch.equal(effnet.encode(images), other.encode(images))


@pytest.mark.parametrize(
    ("images", "message"),
    [
        (torch.rand(2, 64, 64, 3), "channels-last"),
        (torch.rand(3, 64, 64), "one image"),
        (torch.rand(2, 4, 64, 64), "3 RGB channels"),
        (torch.randint(0, 255, (1, 3, 64, 64)), "dtype torch.int64"),
        (torch.rand(1, 3, 64, 64) * 255, r"in \[0, 1\], got values in \[.*, 255\]"),
        (torch.rand(1, 3, 100, 64), "multiples of 32"),
    ],
    ids=["channels_last", "unbatched", "four_channels", "int64", "float_0_255", "size"],
)
def test_bad_images_raise_an_error_naming_the_problem(effnet, images, message):
    with pytest.raises(EncoderError, match=message):
        effnet.encode(images)


def test_unknown_encoder_name_and_unknown_option_are_errors():
    with pytest.raises(EncoderError, match="unknown image encoder 'dino'.*efficientnet_lite0"):
        build_image_encoder("dino")
    with pytest.raises(EncoderError, match="unknown key.*feature_levl"):
        build_image_encoder("efficientnet_lite0", feature_levl="stride16")


def test_dinov2_without_weights_says_where_to_get_them():
    with pytest.raises(WeightsNotFoundError, match="weights_path.*pretrained='hub'"):
        build_image_encoder("dinov2_vits14_reg")


def test_dinov2_missing_weights_file_names_the_file(tmp_path):
    missing = tmp_path / "dinov2_vits14_reg4_pretrain.pth"
    with pytest.raises(WeightsNotFoundError, match=str(missing)):
        build_image_encoder("dinov2_vits14_reg", weights_path=str(missing))


def test_dinov2_hub_is_refused_while_offline(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(EncoderError, match="HF_HUB_OFFLINE=1"):
        build_image_encoder("dinov2_vits14_reg", pretrained="hub")


def test_dinov2_weights_file_maps_every_key(vits_weights):
    path, backbone = vits_weights
    enc = build_image_encoder("dinov2_vits14_reg", weights_path=str(path))
    for key, value in backbone.state_dict().items():
        assert torch.equal(enc.backbone_state_dict()[key], value), key
    images = torch.rand(2, 3, 28, 42)
    out = enc.encode(images)
    assert out.shape == (2, 384, 2, 3) and enc.grid(28, 42) == (2, 3)
    expected = _reference_patches(backbone, images).transpose(1, 2).reshape(2, 384, 2, 3)
    assert torch.allclose(out, expected, atol=1e-6)


def _to_meta_layout(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The same weights under Meta's DINOv2 checkpoint names (dinov2_vits14_reg4_pretrain.pth)."""
    top = {
        "embeddings.cls_token": "cls_token", "embeddings.mask_token": "mask_token",
        "embeddings.register_tokens": "register_tokens", "embeddings.position_embeddings": "pos_embed",
        "embeddings.patch_embeddings.projection.weight": "patch_embed.proj.weight",
        "embeddings.patch_embeddings.projection.bias": "patch_embed.proj.bias",
        "layernorm.weight": "norm.weight", "layernorm.bias": "norm.bias",
    }
    meta = {new: state[old] for old, new in top.items()}
    for i in range(12):
        s = f"encoder.layer.{i}."
        for kind in ("weight", "bias"):
            meta[f"blocks.{i}.attn.qkv.{kind}"] = torch.cat([state[f"{s}attention.{p}_proj.{kind}"] for p in "qkv"])
            meta[f"blocks.{i}.attn.proj.{kind}"] = state[f"{s}attention.o_proj.{kind}"]
            for part in ("norm1", "norm2", "mlp.fc1", "mlp.fc2"):
                meta[f"blocks.{i}.{part}.{kind}"] = state[f"{s}{part}.{kind}"]
        meta[f"blocks.{i}.ls1.gamma"] = state[f"{s}layer_scale1.lambda1"]
        meta[f"blocks.{i}.ls2.gamma"] = state[f"{s}layer_scale2.lambda1"]
    assert len(meta) == len(state) - 12 * 4  # q, k, v (weight+bias) fold into qkv: 6 keys -> 2 per layer
    return meta


def test_dinov2_loads_metas_checkpoint_layout_from_safetensors(vits_weights, tmp_path):
    _, backbone = vits_weights
    meta_file = tmp_path / "dinov2_vits14_reg4_pretrain.safetensors"
    save_file({k: v.contiguous() for k, v in _to_meta_layout(backbone.state_dict()).items()}, str(meta_file))
    enc = build_image_encoder("dinov2_vits14_reg", weights_path=str(meta_file))
    images = torch.rand(1, 3, 28, 28)
    expected = _reference_patches(backbone, images).transpose(1, 2).reshape(1, 384, 2, 2)
    assert torch.allclose(enc.encode(images), expected, atol=1e-6)


def test_dinov2_renamed_and_missing_keys_are_listed(vits_weights, tmp_path):
    state = torch.load(vits_weights[0], weights_only=True)
    state["encoder.layer.3.mlp.fc9.weight"] = state.pop("encoder.layer.3.mlp.fc1.weight")
    del state["layernorm.bias"]
    bad = tmp_path / "renamed.pth"
    torch.save(state, bad)
    with pytest.raises(EncoderError) as err:
        build_image_encoder("dinov2_vits14_reg", weights_path=str(bad))
    text = str(err.value)
    assert str(bad) in text
    assert "missing keys (2): encoder.layer.3.mlp.fc1.weight, layernorm.bias" in text
    assert "unexpected keys (1): encoder.layer.3.mlp.fc9.weight" in text


@pytest.fixture(scope="module")
def vitb_weights(tmp_path_factory):
    """A randomly initialised ViT-B/14-reg (the paper's size) backbone, as safetensors; built once."""
    path = tmp_path_factory.mktemp("dino") / "vitb14_reg.safetensors"
    save_file(build_backbone("dinov2_vitb14_reg").state_dict(), str(path))
    return path


def test_dinov2_checkpoint_of_another_config_is_a_shape_error(vitb_weights):
    # ViT-B/14 weights given to the ViT-S/14 encoder.
    with pytest.raises(EncoderError, match="another config.*file \\(768,\\) vs model \\(384,\\)"):
        build_image_encoder("dinov2_vits14_reg", weights_path=str(vitb_weights))


def test_dinov2_vitb14_from_its_own_weights_gives_768_channels(vitb_weights):
    enc = build_image_encoder("dinov2_vitb14_reg", weights_path=str(vitb_weights))
    assert enc.encode(torch.rand(1, 3, 28, 28)).shape == (1, 768, 2, 2)


def test_dinov2_needs_multiples_of_the_14px_patch(vits_weights):
    enc = build_image_encoder("dinov2_vits14_reg", weights_path=str(vits_weights[0]))
    with pytest.raises(EncoderError, match="multiples of the 14 px patch, got 32x28"):
        enc.encode(torch.rand(1, 3, 32, 28))
