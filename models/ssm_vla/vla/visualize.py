"""The SSM-VLA figure: the paper's latent figure, the VisualCoT frame, and the predicted chunk, for one window.

    visualize("runs/vla-tiny", "datasets/ABC", "vla.png", window=0)

Top (the paper's "Visualization of the latent action"): columns s_t, s_{t+K} .. s_{t+NK} of the LAM's camera;
rows ground truth, F-LAM decodes from the ground-truth tokens (the LAM's own encoding of the window), F-LAM
decodes from the VLA's predicted tokens (argmax of the plan), and |decode(gt) - decode(predicted)|. The row titles
carry the plan's token accuracy. Middle: the current frame, VisualCoT's predicted frame at t + offset and the real
one, predicted and real depth. Bottom: the sampled chunk (10 Euler steps) against the executed actions, per column.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import default_collate

from ssm_vla.frames import resize_square
from ssm_vla.lam.metrics import psnr
from ssm_vla.training.records import pyplot, save_figure
from ssm_vla.vla.checkpoint import VlaRunError
from ssm_vla.vla.data import VlaWindows, dataset_instructions, embed_instructions, feature_cache
from ssm_vla.vla.module import VlaModule
from ssm_vla.vla.policy import build_frozen_encoders, load_vla


@dataclass
class VlaFigure:
    path: Path
    episode: int
    t: int
    latent_accuracy: float | None
    psnr_next_rgb: float | None
    psnr_next_rgb_copy: float | None
    action_mse: float  # normalised, over the valid rows of this window

    def mapping(self) -> dict[str, Any]:
        return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(self).items()}


def _image(ax, image, title: str, cmap=None, vmin=None, vmax=None) -> None:
    ax.imshow(image, cmap=cmap, vmin=vmin, vmax=vmax)
    ax.set_title(title, fontsize=7)
    ax.axis("off")


@torch.no_grad()
def visualize(ckpt: str | Path, data: str | Path, out: str | Path, window: int = 0, split: str = "val",
              lam: str | Path | None = None, frozen=None) -> VlaFigure:
    """Draw the figure for window `window` of `split` (among windows with latent targets when the model plans).
    `frozen`: (image encoder, language encoder, LPIPS) to reuse instead of building them (tests)."""
    from ssm_vla.data.dataset import Dataset, DatasetError
    from ssm_vla.lam.train import load_lam

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise VlaRunError(f"{out}: the figure is written as PNG; name it FILE.png")
    model, spec, checkpoint = load_vla(ckpt)
    cfg = model.config
    try:
        dataset = Dataset(data)
    except DatasetError as exc:
        raise VlaRunError(str(exc)) from None
    image_encoder, language_encoder = frozen[:2] if frozen else build_frozen_encoders(cfg)
    cache = feature_cache(dataset, cfg, image_encoder, progress=False)
    language = embed_instructions(language_encoder, dataset_instructions(dataset), str(dataset.root))
    tokens_table = None
    if cfg.uses_latent:
        from ssm_vla.vla.data import LamTokens, ensure_lam_tokens

        lam = lam or (spec.lam or {}).get("run")
        if not lam:
            raise VlaRunError(f"{checkpoint.path}: no F-LAM recorded; pass --lam")
        path, _ = ensure_lam_tokens(lam, dataset, progress=False)
        tokens_table = LamTokens(path, dataset)
    windows = VlaWindows(dataset, cfg, split, cache, language, tokens_table)
    candidates = [i for i, (e, t) in enumerate(windows.index)
                  if tokens_table is None or tokens_table.at(e, t) is not None]
    if not candidates:
        raise VlaRunError(f"{dataset.root}: no {split} windows to draw")
    if not 0 <= window < len(candidates):
        raise VlaRunError(f"--window {window}: the {split} split has {len(candidates)} windows to draw (0..{len(candidates) - 1})")
    index = candidates[window]
    episode, t = windows.index[index]
    batch = default_collate([windows[index]])
    module = VlaModule(cfg, spec.normalization, spec.action_dim, lpips=frozen[2] if frozen else None)
    module.model = model  # the trained one
    module.eval()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        step = module(batch)
        chunk = model.sample_actions(step.states, torch.randn_like(step.inputs.actions))
    x = step.inputs
    actions_pred = model.normalizer.denormalize_actions(chunk)[0].numpy()
    actions_true = batch["actions"][0].numpy()
    valid = x.action_valid[0].numpy()
    action_mse = float(((chunk - x.actions).pow(2).mean(-1)[0][x.action_valid[0]]).mean())

    plt = pyplot()
    arrays = dataset.load(episode)
    n = cfg.latent.future if cfg.uses_latent else 0
    rows = (4 if n else 0) + (1 if cfg.uses_vision else 0) + 1
    cols = max(n + 1, 5)
    fig = plt.figure(figsize=(2.2 * cols, 2.2 * rows + 1.0))
    grid = fig.add_gridspec(rows, cols)
    row = 0
    accuracy = None
    if n:
        lam_module, _ = load_lam(lam)
        lcfg = lam_module.config
        cam, size, stride = lcfg.cameras[0], lcfg.image_size, lcfg.stride
        length = dataset.episodes[episode]["length"]
        steps = [min(t + k * stride, length - 1) for k in range(n + 1)]
        frames = torch.from_numpy(arrays[f"rgb.{cam}"][steps])
        small = resize_square(frames.movedim(-1, -3).float() / 255.0, size)  # (n+1, 3, S, S)
        features = lam_module.encode_frames(small[None])
        gt_tokens = lam_module.model.encode(features).indices  # (1, N, T)
        predicted = step.latent_logits.argmax(-1)
        accuracy = float((predicted == x.tokens).float().mean())
        gt_decode = lam_module.model.decode_tokens(features[:, 0], small[:1], gt_tokens).rgb[0]
        vla_decode = lam_module.model.decode_tokens(features[:, 0], small[:1], predicted).rgb[0]
        for k in range(n + 1):
            label = "s_t" if k == 0 else f"s_(t+{k * stride})"
            _image(fig.add_subplot(grid[0, k]), small[k].permute(1, 2, 0).numpy(), f"ground truth {label}")
            if k == 0:
                continue
            g, p = gt_decode[k - 1], vla_decode[k - 1]
            _image(fig.add_subplot(grid[1, k]), g.permute(1, 2, 0).numpy(),
                   f"F-LAM decode, gt tokens ({float(psnr(g, small[k])):.1f} dB)")
            _image(fig.add_subplot(grid[2, k]), p.permute(1, 2, 0).numpy(),
                   f"decode, VLA tokens ({float((predicted[0, k - 1] == x.tokens[0, k - 1]).float().mean()):.2f} acc)")
            _image(fig.add_subplot(grid[3, k]), (g - p).abs().mean(0).numpy(), "|difference|", cmap="magma",
                   vmin=0, vmax=0.5)
        row = 4
    psnr_pred = psnr_copy = None
    if cfg.uses_vision:
        frame = step.frame
        cur, nxt = x.current_rgb[0], x.next_rgb[0]
        psnr_pred, psnr_copy = float(psnr(frame.rgb[0], nxt)), float(psnr(cur, nxt))
        _image(fig.add_subplot(grid[row, 0]), cur.permute(1, 2, 0).numpy(), f"{cfg.vision.camera} s_t")
        _image(fig.add_subplot(grid[row, 1]), frame.rgb[0].permute(1, 2, 0).numpy(),
               f"VisualCoT s_(t+{cfg.vision.offset}) ({psnr_pred:.1f} dB; copy {psnr_copy:.1f})")
        _image(fig.add_subplot(grid[row, 2]), nxt.permute(1, 2, 0).numpy(), f"real s_(t+{cfg.vision.offset})")
        if frame.depth is not None:
            vmax = float(x.next_depth[0].max()) or 1.0
            _image(fig.add_subplot(grid[row, 3]), frame.depth[0].numpy(), "predicted depth (m)", "turbo", 0, vmax)
            _image(fig.add_subplot(grid[row, 4]), x.next_depth[0].numpy(), "real depth (m)", "turbo", 0, vmax)
        row += 1
    labels = spec.action_labels or tuple(f"a{i}" for i in range(spec.action_dim))
    sub = grid[row, :].subgridspec(1, len(labels))
    steps = np.arange(len(actions_true))
    for j, label in enumerate(labels):
        ax = fig.add_subplot(sub[0, j])
        ax.plot(steps[valid], actions_true[valid, j], "k.-", label="executed")
        ax.plot(steps, actions_pred[:, j], "r.--", label="predicted")
        ax.set_title(label, fontsize=7)
        ax.tick_params(labelsize=6)
        if j == 0:
            ax.legend(fontsize=6)
    instruction = dataset.instruction_at(episode, t)
    fig.suptitle(f"{checkpoint.path.parent.parent.name} step {checkpoint.step}: episode {episode}, t = {t}, "
                 f"\"{instruction}\" (chunk MSE {action_mse:.3f} normalised)", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out)
    return VlaFigure(out, episode, t, accuracy, psnr_pred, psnr_copy, action_mse)


__all__ = ["VlaFigure", "visualize"]
