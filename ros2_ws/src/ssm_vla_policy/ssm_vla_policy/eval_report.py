"""What an evaluation looks like to a person (ROS-free): rollout GIFs and PNG strips, and an HTML report.

A rollout frame shows the scene camera as the policy saw it, the VisualCoT frame it predicted from that
observation beside it, the instruction, and the latent plan (the F-LAM codes, one group per future keyframe).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

SCALE = 2  # 128 px frames are small on a screen
TEXT_H = 34


@dataclass
class RolloutFrame:
    sim_s: float  # since the subtask started
    scene: np.ndarray  # (h, w, 3) uint8
    visual_cot: np.ndarray | None  # the newest predicted frame at that time
    plan: tuple[int, ...] | None  # the newest latent plan's tokens
    tokens_per_keyframe: int = 4


def _verdict(success: bool) -> str:
    # Stamped on every panel: "SUCCESS" alone over the first frame reads as done at t = 0.
    return f"episode: {'SUCCESS' if success else 'FAILED (time limit)'}"


def _panel(frame: RolloutFrame, instruction: str, verdict: str) -> Image.Image:
    h, w = frame.scene.shape[:2]
    size = (w * SCALE, h * SCALE)
    canvas = Image.new("RGB", (2 * size[0], size[1] + 2 * TEXT_H), (20, 20, 20))
    canvas.paste(Image.fromarray(frame.scene).resize(size, Image.NEAREST), (0, TEXT_H))
    if frame.visual_cot is not None:
        canvas.paste(Image.fromarray(frame.visual_cot).resize(size, Image.BILINEAR), (size[0], TEXT_H))
    draw = ImageDraw.Draw(canvas)
    draw.text((4, 2), f"{instruction}", fill=(255, 255, 255))
    draw.text((4, 17), f"t = {frame.sim_s:5.1f} s   {verdict}", fill=(255, 220, 120))
    draw.text((size[0] + 4, TEXT_H + 2), "VisualCoT (predicted)", fill=(120, 220, 255))
    if frame.plan:
        k = frame.tokens_per_keyframe
        groups = [" ".join(f"{t:2d}" for t in frame.plan[i:i + k]) for i in range(0, len(frame.plan), k)]
        draw.text((4, size[1] + TEXT_H + 4), "latent plan: " + " | ".join(groups), fill=(200, 255, 200))
    return canvas


def write_rollout_gif(frames: Sequence[RolloutFrame], instruction: str, success: bool, path: Path,
                      every: int = 2) -> Path:
    """An animated GIF of a subtask (every `every`-th observation; 10 Hz observations -> 5 fps, real time)."""
    verdict = _verdict(success)
    chosen = list(frames[::every]) or list(frames[-1:])
    images = [_panel(f, instruction, verdict) for f in chosen]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(100 * every), loop=0,
                   optimize=True)
    return path


def write_rollout_strip(frames: Sequence[RolloutFrame], instruction: str, success: bool, path: Path,
                        count: int = 6) -> Path:
    """A PNG of `count` moments of a subtask, evenly spaced in sim time from start to end, in rows of three."""
    verdict = _verdict(success)
    # Spaced by time, not by index: a frame the viewer missed under load must not shift every later pick.
    times = np.array([f.sim_s for f in frames])
    targets = np.linspace(times[0], times[-1], min(count, len(frames)))
    picks = [frames[int(np.argmin(np.abs(times - t)))] for t in targets]
    panels = [_panel(f, instruction, verdict) for f in picks]
    w, h = panels[0].size
    cols = min(3, len(panels))
    rows = (len(panels) + cols - 1) // cols
    strip = Image.new("RGB", (cols * w, rows * h), (0, 0, 0))
    for i, panel in enumerate(panels):
        strip.paste(panel, ((i % cols) * w, (i // cols) * h))
    path.parent.mkdir(parents=True, exist_ok=True)
    strip.save(path)
    return path


def write_task_bars(per_task: dict, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(per_task)
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(tasks) + 1.2))
    rates = [per_task[t]["success"] for t in tasks]
    ax.barh(tasks, rates, color="#4c72b0")
    for i, t in enumerate(tasks):
        ax.text(min(rates[i] + 0.01, 0.85), i, f"{per_task[t]['successes']}/{per_task[t]['episodes']}",
                va="center")
    ax.set_xlim(0, 1)
    ax.set_xlabel("success rate")
    ax.set_title(title)
    ax.invert_yaxis()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_html(report: dict, bars: Path, rollouts: Sequence[dict], path: Path) -> Path:
    """The summary table, per-task bars and every rollout GIF the run kept, as one page."""
    e = html.escape
    rows = "".join(f"<tr><td>{e(t)}</td><td>{v['successes']}/{v['episodes']}</td><td>{v['success']:.2f}</td>"
                   f"<td>{v['mean_sim_s_to_success'] if v['mean_sim_s_to_success'] is not None else '-'}</td></tr>"
                   for t, v in report["per_task"].items())
    after = ", ".join(f"{r:.2f}" for r in report["success_after"])
    clips = "".join(f"<figure><img src='{e(r['gif'])}'><figcaption>{e(r['task'])} (seed {r['seed']}): "
                    f"{'success' if r['success'] else 'failed'} after {r['sim_s']:.1f} s &mdash; "
                    f"&ldquo;{e(r['instruction'])}&rdquo;</figcaption></figure>" for r in rollouts)
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>ssm-vla eval</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} td,th{{padding:2px 10px}}
figure{{display:inline-block;margin:6px}} img{{max-width:520px}}</style></head><body>
<h1>Closed-loop evaluation</h1>
<p>Policy <code>{e(str(report.get('checkpoint') or report['policy']))}</code>, variant {e(report['variant'])},
{report['chains']} chains of {report['chain_length']} (seeds {report['seed']}..{report['seed'] + report['planned'] - 1}),
{e(report['timing'])} timing. Average length <b>{report['avg_len']:.2f}</b>; success after 1..k: {after}.
Policy latency p50 {report.get('latency_p50_ms')} ms, p99 {report.get('latency_p99_ms')} ms; executor holds for a
late chunk: {report.get('late_chunk_holds')}.</p>
<table border="1" cellspacing="0"><tr><th>task</th><th>successes</th><th>rate</th><th>mean sim s to success</th></tr>
{rows}</table><p><img src="{e(bars.name)}"></p>
<h2>Rollouts</h2><p>Scene camera as the policy saw it (left), its VisualCoT frame (right), the latent plan below.</p>
{clips}</body></html>"""
    path.write_text(page, encoding="utf-8")
    return path
