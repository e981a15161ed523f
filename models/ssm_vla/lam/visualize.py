"""The paper's LAM figure: current frame, ground-truth future keyframes, their reconstructions decoded from the
encoded latent tokens, and the absolute differences, for RGB and depth, on a few validation windows.

    visualize("runs/lam-tiny", "datasets/A", "lam.png", windows=3)

Layout: one block of N+1 columns per window (the current frame s_t, then s_{t+K} .. s_{t+NK}), side by side; rows
RGB ground truth, RGB reconstruction, |RGB difference| (channel mean), then the same for depth (turbo colour map,
metres; black = no return). Reconstructions are what the decoder makes of the current frame and the *quantised*
tokens the encoder chose, exactly the path the VLA's predicted tokens will take. Each reconstruction is titled
with its PSNR and, for the first keyframe row, the copy-the-current-frame baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import default_collate

from ssm_vla.lam.checkpoint import LamRunError
from ssm_vla.lam.metrics import psnr
from ssm_vla.lam.module import frames_from_batch
from ssm_vla.lam.train import load_lam, open_windows, spread


@dataclass
class Figure:
    path: Path
    windows: list[dict[str, int]]  # episode, t of each drawn window
    camera: str
    psnr_rgb: float  # over the drawn reconstructions
    psnr_rgb_copy: float


@torch.no_grad()
def visualize(ckpt: str | Path, data: str | Path, out: str | Path, windows: int = 3, split: str = "val",
              camera: str | None = None, frozen=None) -> Figure:
    from ssm_vla.data.dataset import Dataset

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise LamRunError(f"{out}: the figure is written as PNG; name it FILE.png")
    if windows < 1:
        raise LamRunError(f"--windows must be >= 1, got {windows}")
    module, _ = load_lam(ckpt, frozen=frozen)
    dataset = Dataset(data)
    camera = camera or module.config.cameras[0]
    if camera not in dataset.cameras:
        raise LamRunError(f"{dataset.root}: no camera {camera!r}; the dataset has {', '.join(dataset.cameras)}")
    cfg = replace(module.config, cameras=(camera,))
    ws = open_windows(dataset, cfg, split)
    if not len(ws):
        raise LamRunError(f"{dataset.root}: no {split} windows to draw")
    picks = spread(len(ws), windows)
    samples = [ws[i] for i in picks]
    batch = default_collate(samples)
    frames = frames_from_batch(batch, cfg)
    device = next(module.model.parameters()).device
    current, future = frames.current_rgb.to(device), frames.future_rgb.to(device)
    features = module.encode_frames(torch.cat([current[:, None], future], dim=1))
    result = module.model(features, current if cfg.transformer.decoder_pixel_input else None)
    rgb_hat, depth_hat = result.rgb.cpu(), None if result.depth is None else result.depth.cpu()
    current_depth = batch[f"history.depth.{camera}"][:, -1].float()
    target_depth = batch[f"future.depth.{camera}"].float()
    if current_depth.shape[-1] != cfg.image_size:  # show depth at the LAM's resolution (nearest: holes stay holes)
        resize = torch.nn.functional.interpolate
        current_depth = resize(current_depth[:, None], size=(cfg.image_size,) * 2, mode="nearest-exact")[:, 0]
        target_depth = resize(target_depth, size=(cfg.image_size,) * 2, mode="nearest-exact")
    _draw(out, current.cpu(), future.cpu(), rgb_hat, current_depth, target_depth, depth_hat,
          [(int(s["episode"]), int(s["t"])) for s in samples], cfg.stride)
    copy = current.cpu()[:, None].expand_as(future)
    return Figure(out, [{"episode": int(s["episode"]), "t": int(s["t"])} for s in samples], camera,
                  float(psnr(rgb_hat, future.cpu())), float(psnr(copy, future.cpu())))


def _img(x: torch.Tensor) -> np.ndarray:
    return x.permute(1, 2, 0).clamp(0, 1).numpy()


def _draw(out: Path, current, future, rgb_hat, current_depth, target_depth, depth_hat, where, stride: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b, n = future.shape[:2]
    rows = 6 if depth_hat is not None else 3
    cols = b * (n + 1)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 1.05, rows * 1.12), squeeze=False)
    labels = ["RGB: ground truth", "RGB: from tokens", "|RGB diff|", "depth: ground truth", "depth: from tokens",
              "|depth diff| (m)"]
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_visible(False)
    for i in range(b):
        c0 = i * (n + 1)
        valid = target_depth[i] > 0
        lo = float(target_depth[i][valid].min()) if bool(valid.any()) else 0.0
        hi = float(target_depth[i][valid].max()) if bool(valid.any()) else 1.0
        axes[0, c0].imshow(_img(current[i]))
        axes[0, c0].set_title(f"ep {where[i][0]} t={where[i][1]}\ncurrent", fontsize=6)
        for r in range(1, rows):
            if r != 3:
                axes[r, c0].text(0.5, 0.5, labels[r], ha="center", va="center", fontsize=6, wrap=True,
                                 transform=axes[r, c0].transAxes)
        for k in range(n):
            c = c0 + k + 1
            axes[0, c].imshow(_img(future[i, k]))
            axes[0, c].set_title(f"t+{(k + 1) * stride}", fontsize=6)
            axes[1, c].imshow(_img(rgb_hat[i, k]))
            axes[1, c].set_title(f"{float(psnr(rgb_hat[i, k], future[i, k])):.1f} dB "
                                 f"(copy {float(psnr(current[i], future[i, k])):.1f})", fontsize=5)
            axes[2, c].imshow((rgb_hat[i, k] - future[i, k]).abs().mean(0).numpy(), cmap="inferno", vmin=0, vmax=0.5)
            if depth_hat is not None:
                axes[3, c].imshow(np.ma.masked_equal(target_depth[i, k].numpy(), 0), cmap="turbo", vmin=lo, vmax=hi)
                axes[4, c].imshow(depth_hat[i, k].numpy(), cmap="turbo", vmin=lo, vmax=hi)
                err = np.where(target_depth[i, k].numpy() > 0, (depth_hat[i, k] - target_depth[i, k]).abs().numpy(), 0)
                axes[5, c].imshow(err, cmap="magma", vmin=0, vmax=max(0.05, (hi - lo) / 2))
        if depth_hat is not None:
            axes[3, c0].imshow(np.ma.masked_equal(current_depth[i].numpy(), 0), cmap="turbo", vmin=lo, vmax=hi)
    for ax in axes.flat:
        ax.set_facecolor("black" if ax.images else "white")
    fig.suptitle("Farsighted-LAM: frames, reconstructions from the latent tokens, differences", fontsize=8)
    fig.tight_layout(pad=0.2, h_pad=0.3, w_pad=0.1, rect=(0, 0, 1, 0.95))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=72)  # 2 windows stay under ~300 KB
    plt.close(fig)
