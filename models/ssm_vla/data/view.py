"""Pictures of an episode: a contact sheet (PNG) with its actions plotted, or a video (MP4)."""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib
import numpy as np

from ssm_vla.data.dataset import Dataset, DatasetError

matplotlib.use("Agg")  # files only: no display on robots and CI machines
import matplotlib.pyplot as plt

DEPTH_RANGE_M = (0.0, 1.5)


def depth_colour(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> RGB uint8 (turbo colour map; no return = black)."""
    metres = depth_mm.astype(np.float32) / 1000.0
    scaled = np.clip((metres - DEPTH_RANGE_M[0]) / (DEPTH_RANGE_M[1] - DEPTH_RANGE_M[0]), 0, 1)
    colour = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    colour[depth_mm == 0] = 0
    return colour


def _title(dataset: Dataset, index: int) -> str:
    e = dataset.episodes[index]
    outcome = "success" if e["success"] else f"FAILED {e['failure_reason']}".strip()
    return f"episode {index}: {' -> '.join(e['tasks'])} (seed {e['seed']}, variant {e['variant']}, {outcome})"


def contact_sheet(dataset: Dataset, index: int, out: str | Path, columns: int = 8) -> Path:
    """Frames of every camera (RGB and depth) at `columns` evenly spaced steps, and the actions."""
    arrays = dataset.load(index)
    length = dataset.episodes[index]["length"]
    steps = np.unique(np.linspace(0, length - 1, min(columns, length)).round().astype(int))
    rows = [(c, "rgb") for c in dataset.cameras] + [(c, "depth") for c in dataset.cameras]
    labels = dataset.index["action_labels"]
    fig = plt.figure(figsize=(2.0 * len(steps), 2.0 * len(rows) + 3.2), dpi=100)
    grid = fig.add_gridspec(len(rows) + 2, len(steps), height_ratios=[1] * len(rows) + [0.8, 0.8])
    for r, (camera, kind) in enumerate(rows):
        for c, step in enumerate(steps):
            ax = fig.add_subplot(grid[r, c])
            image = arrays[f"rgb.{camera}"][step] if kind == "rgb" else depth_colour(arrays[f"depth_mm.{camera}"][step])
            ax.imshow(image)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"t={arrays['time_s'][step]:.1f} s", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{camera} {kind}", fontsize=8)
    time_s = arrays["time_s"]
    actions = arrays["actions"]
    for row, columns_, name in ((len(rows), range(3), "position"), (len(rows) + 1, range(3, actions.shape[1]),
                                                                         "rotation / gripper")):
        ax = fig.add_subplot(grid[row, :])
        for j in columns_:
            ax.plot(time_s, actions[:, j], label=labels[j], linewidth=1)
        for step in steps:
            ax.axvline(time_s[step], color="0.8", linewidth=0.5)
        ax.set_ylabel(f"{dataset.index['action_space']}\n{name}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right", ncol=len(columns_))
        ax.tick_params(labelsize=7)
    ax.set_xlabel("time (s)", fontsize=8)
    fig.suptitle(_title(dataset, index) + f"\n\"{dataset.instruction_at(index, 0)}\"", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def video(dataset: Dataset, index: int, out: str | Path, fps: float | None = None) -> Path:
    """Every step: the cameras side by side (RGB over depth) with the step's action written under them."""
    arrays = dataset.load(index)
    length = dataset.episodes[index]["length"]
    fps = fps or 1.0 / dataset.index["control_period_s"]
    labels = dataset.index["action_labels"]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    try:
        for step in range(length):
            top = np.concatenate([arrays[f"rgb.{c}"][step] for c in dataset.cameras], axis=1)
            bottom = np.concatenate([depth_colour(arrays[f"depth_mm.{c}"][step]) for c in dataset.cameras], axis=1)
            frame = np.concatenate([top, bottom], axis=0)
            scale = max(1, 480 // frame.shape[0])
            frame = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            panel = np.full((60, frame.shape[1], 3), 255, np.uint8)
            text = "  ".join(f"{label}={value:+.3f}" for label, value in zip(labels, arrays["actions"][step]))
            cv2.putText(panel, f"t={arrays['time_s'][step]:.1f}s  {dataset.instruction_at(index, step)}", (5, 20),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
            cv2.putText(panel, text, (5, 45), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
            frame = np.concatenate([frame, panel], axis=0)
            if writer is None:
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (frame.shape[1], frame.shape[0]))
                if not writer.isOpened():
                    raise DatasetError(f"{out}: OpenCV cannot write an MP4 video here")
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
    finally:
        if writer is not None:
            writer.release()
    return out


def view_episode(dataset: Dataset, index: int, out: str | Path) -> Path:
    suffix = Path(out).suffix.lower()
    if suffix == ".png":
        return contact_sheet(dataset, index, out)
    if suffix in (".mp4", ".avi"):
        return video(dataset, index, out)
    raise DatasetError(f"{out}: write a .png contact sheet or an .mp4 video, not {suffix or 'no extension'}")
