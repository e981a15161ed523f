"""DINOv2 with registers (ViT-S/14, ViT-B/14): the paper's frozen image encoder.

The architecture is transformers' `Dinov2WithRegistersModel` (timm's cannot be used here: timm imports
torchvision, and PyPI's torchvision does not import beside the CPU build of torch this project pins).
No registry ships DINOv2 weights, so real weights come from a file (`weights_path`) or, only when asked
with `pretrained="hub"` on a machine that can reach the Hugging Face hub, from the hub.

A weights file may be any of:
- Meta's original checkpoint, e.g. dinov2_vits14_reg4_pretrain.pth (keys cls_token, blocks.N.attn.qkv...);
- the hub's facebook/dinov2-with-registers-{small,base} model.safetensors (keys embeddings..., encoder.layer...);
- a state dict of this module's own backbone (what `backbone_state_dict()` returns).
.pth files are read with torch.load(weights_only=True): no pickled code runs. Every key must map: the
loader lists missing, unexpected and mis-shaped keys.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import torch

from ssm_vla.encoders.base import (
    EncoderError,
    ImageEncoder,
    WeightsNotFoundError,
    load_exact,
)

PATCH = 14

# name -> (hidden size, heads, hub repository). Both have 12 layers, 4 registers, 518 px position grid.
VARIANTS: dict[str, tuple[int, int, str]] = {
    "dinov2_vits14_reg": (384, 6, "facebook/dinov2-with-registers-small"),
    "dinov2_vitb14_reg": (768, 12, "facebook/dinov2-with-registers-base"),
}


@dataclass
class DinoV2Config:
    """weights_path: a weights file (see the module docstring). pretrained: "hub" to download instead."""

    weights_path: str | None = None
    pretrained: str | None = None


def backbone_config(name: str):
    """The transformers config of variant `name` (ViT-S/14 or ViT-B/14 with 4 registers)."""
    from transformers import Dinov2WithRegistersConfig

    if name not in VARIANTS:
        raise EncoderError(f"unknown DINOv2 variant {name!r}; known: {', '.join(VARIANTS)}")
    hidden, heads, _ = VARIANTS[name]
    return Dinov2WithRegistersConfig(
        hidden_size=hidden, num_hidden_layers=12, num_attention_heads=heads, mlp_ratio=4, patch_size=PATCH,
        image_size=518, num_register_tokens=4, layerscale_value=1.0, layer_norm_eps=1e-6, qkv_bias=True,
    )


def build_backbone(name: str):
    """A randomly initialised backbone of variant `name` (tests write its state dict to a file)."""
    from transformers import Dinov2WithRegistersModel

    return Dinov2WithRegistersModel(backbone_config(name))


class DinoV2Encoder(ImageEncoder):
    """Frozen DINOv2 patch features (final layer norm applied; CLS and register tokens dropped).

    Output [B, C, H/14, W/14] with C = 384 (ViT-S) or 768 (ViT-B). H and W must be multiples of 14;
    the paper size is 224 (16x16 patches). Position embeddings are interpolated from the 518 px grid.
    Inputs are normalised with the ImageNet mean/std DINOv2 was trained with.
    """

    input_size = 224
    stride = PATCH

    def __init__(self, name: str, config: DinoV2Config | None = None) -> None:
        super().__init__()
        config = config or DinoV2Config()
        if name not in VARIANTS:
            raise EncoderError(f"unknown DINOv2 variant {name!r}; known: {', '.join(VARIANTS)}")
        self.name = name
        self.feature_dim = VARIANTS[name][0]
        self.config = config
        # Find the weights before building the (large) model, so a missing file fails at once.
        if config.pretrained is not None and config.weights_path is not None:
            raise EncoderError(f"{name}: give either weights_path or pretrained='hub', not both")
        if config.pretrained is not None:
            if config.pretrained != "hub":
                raise EncoderError(f"{name}: pretrained must be 'hub' (or unset), got {config.pretrained!r}")
            state = _hub_state_dict(name)
            where = f"{name} weights from the hub ({VARIANTS[name][2]})"
        elif config.weights_path is not None:
            path = Path(config.weights_path)
            state = read_weights_file(path, name)
            where = f"{name} weights {path}"
        else:
            raise WeightsNotFoundError(
                f"{name}: no weights given. No package ships DINOv2 weights: pass weights_path=<file> (Meta's "
                f"{name.replace('_reg', '_reg4')}_pretrain.pth or the hub's {VARIANTS[name][2]} model.safetensors), "
                "or pretrained='hub' on a machine that can reach the Hugging Face hub. "
                "The offline default image encoder is 'efficientnet_lite0'."
            )
        self.backbone = build_backbone(name)
        load_exact(self.backbone, to_backbone_keys(state, where), where)
        self.register_buffer("_mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1), persistent=False)
        self.freeze()

    def backbone_state_dict(self) -> dict[str, torch.Tensor]:
        return self.backbone.state_dict()

    def check_size(self, height: int, width: int) -> None:
        if height < PATCH or width < PATCH or height % PATCH or width % PATCH:
            raise EncoderError(
                f"{self.name}: image height and width must be multiples of the 14 px patch, got {height}x{width} "
                f"(e.g. 224 = 16 patches; resize or crop first)"
            )

    def _features(self, images: torch.Tensor) -> torch.Tensor:
        b, _, h, w = images.shape
        tokens = self.backbone(pixel_values=(images - self._mean) / self._std).last_hidden_state
        patches = tokens[:, 1 + self.backbone.config.num_register_tokens :]  # drop CLS + registers
        return patches.transpose(1, 2).reshape(b, self.feature_dim, h // PATCH, w // PATCH)


def read_weights_file(path: Path, who: str) -> dict[str, torch.Tensor]:
    """Tensors of a .safetensors, .pth/.pt or .bin file; the error names the file if it is missing or unreadable."""
    if not path.is_file():
        raise WeightsNotFoundError(f"{who}: weights file {path} not found")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            return load_file(str(path))
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any reader failure is reported with the file's name
        raise EncoderError(f"{who}: cannot read weights file {path}: {exc}") from None
    # Training checkpoints often wrap the weights: {"model": {...}} / {"state_dict": {...}} / {"teacher": ...}.
    for key in ("model", "state_dict", "teacher"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise EncoderError(f"{who}: {path} holds a {type(state).__name__}, not a state dict")
    return state


# Meta's DINOv2 names -> transformers' (per block, after "blocks.N.").
_META_BLOCK = {
    "norm1.": "norm1.", "norm2.": "norm2.", "attn.proj.": "attention.o_proj.", "ls1.gamma": "layer_scale1.lambda1",
    "ls2.gamma": "layer_scale2.lambda1", "mlp.fc1.": "mlp.fc1.", "mlp.fc2.": "mlp.fc2.",
}
_META_TOP = {
    "cls_token": "embeddings.cls_token", "mask_token": "embeddings.mask_token",
    "register_tokens": "embeddings.register_tokens", "pos_embed": "embeddings.position_embeddings",
    "patch_embed.proj.weight": "embeddings.patch_embeddings.projection.weight",
    "patch_embed.proj.bias": "embeddings.patch_embeddings.projection.bias",
    "norm.weight": "layernorm.weight", "norm.bias": "layernorm.bias",
}
# The hub's (pre-5.0 transformers) attention names -> today's.
_HUB_RENAMES = (
    ("attention.attention.query.", "attention.q_proj."), ("attention.attention.key.", "attention.k_proj."),
    ("attention.attention.value.", "attention.v_proj."), ("attention.output.dense.", "attention.o_proj."),
)


def to_backbone_keys(state: dict[str, torch.Tensor], where: str) -> dict[str, torch.Tensor]:
    """Map Meta or hub DINOv2 keys onto the backbone's; keys that match no rule are kept (and reported)."""
    if "blocks.0.attn.qkv.weight" in state or "cls_token" in state:
        return _from_meta(state, where)
    out = {}
    for key, value in state.items():
        key = key.removeprefix("dinov2_with_registers.")
        for old, new in _HUB_RENAMES:
            key = key.replace(old, new)
        out[key] = value
    return out


def _from_meta(state: dict[str, torch.Tensor], where: str) -> dict[str, torch.Tensor]:
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        if key in _META_TOP:
            # Meta stores mask_token as [1, C]; so does transformers. Shapes are checked by load_exact.
            out[_META_TOP[key]] = value
            continue
        m = re.fullmatch(r"blocks\.(\d+)\.(.+)", key)
        if m is None:
            out[key] = value  # not a DINOv2 key: load_exact lists it as unexpected
            continue
        layer, rest = f"encoder.layer.{m.group(1)}.", m.group(2)
        if rest in ("attn.qkv.weight", "attn.qkv.bias"):
            if value.shape[0] % 3:
                raise EncoderError(f"{where}: {key} has shape {tuple(value.shape)}, not 3 stacked q, k, v")
            kind = rest.rsplit(".", 1)[1]
            for part, chunk in zip(("q_proj", "k_proj", "v_proj"), value.chunk(3, dim=0)):
                out[f"{layer}attention.{part}.{kind}"] = chunk.contiguous()
            continue
        for old, new in _META_BLOCK.items():
            if rest.startswith(old):
                out[layer + new + rest[len(old):]] = value
                break
        else:
            out[key] = value
    return out


def _hub_state_dict(name: str) -> dict[str, torch.Tensor]:
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False"):
        raise EncoderError(
            f"{name}: pretrained='hub' needs the Hugging Face hub, but HF_HUB_OFFLINE={os.environ['HF_HUB_OFFLINE']} "
            "(ssm_vla.encoders sets it to 1 unless you set it yourself): run with HF_HUB_OFFLINE=0 on a machine "
            "that can reach the hub, or download the file and pass weights_path"
        )
    repo = VARIANTS[name][2]
    try:
        from huggingface_hub import hf_hub_download

        path = hf_hub_download(repo, "model.safetensors")
    except Exception as exc:  # noqa: BLE001 - network errors come in many types; name the repo and the way out
        raise EncoderError(
            f"{name}: cannot download {repo}/model.safetensors from the hub ({type(exc).__name__}: {exc}); "
            "pass weights_path=<local file> instead"
        ) from None
    return read_weights_file(Path(path), name)
