"""Figures of bc-pour that need the models' code: a pour's frames with the recorded slots
merged to 4, 6 and 8 (study A's slot-count figure), saved under `figures/` for the report."""

from __future__ import annotations

import pathlib

import numpy as np

from analysis.replay import open_episode, open_run
from pipelines.models.merge import merge_slots
from recorder.records import SLOT_COLOURS

COUNTS = (4, 6, 8)


def _colour(masks: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    palette = np.asarray(SLOT_COLOURS, np.float32)
    hard = masks.argmax(axis=0)
    colours = palette[hard % len(palette)]
    if colours.shape[:2] != rgb.shape[:2]:
        ys = np.linspace(0, colours.shape[0] - 1, rgb.shape[0]).round().astype(int)
        xs = np.linspace(0, colours.shape[1] - 1, rgb.shape[1]).round().astype(int)
        colours = colours[ys][:, xs]
    return (0.45 * rgb + 0.55 * colours).astype(np.uint8)


def slot_merge_figure(run_dir: pathlib.Path, out: pathlib.Path) -> pathlib.Path | None:
    """First, middle and last encoded frame of the run's first episode: the image and its
    recorded slots merged to 4, 6 and 8. None when the run has no recorded slots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = open_run(run_dir).episode_paths
    if not paths:
        return None
    with open_episode(paths[0]) as ep:
        sets = list(ep.iter_slots())
        if not sets:
            return None
        picks = [sets[0], sets[len(sets) // 2], sets[-1]]
        rows = [(t, s, ep.frame(s.camera, time_ns=t).rgb) for t, s in picks]
        seed = ep.info.seed
    fig, axes = plt.subplots(len(rows), 1 + len(COUNTS), figsize=(2.2 * (1 + len(COUNTS)), 2.2 * len(rows)))
    for r, (t, slots, rgb) in enumerate(rows):
        axes[r, 0].imshow(rgb)
        axes[r, 0].set_ylabel(f"t = {t / 1e9:.1f} s", fontsize=8)
        masks = slots.masks.astype(np.float32) / (255.0 if slots.masks.dtype == np.uint8 else 1.0)
        for c, n in enumerate(COUNTS, start=1):
            merged = merge_slots(slots.slots.astype(np.float64), masks, num=min(n, len(masks)))
            axes[r, c].imshow(_colour(merged.masks, rgb))
            if r == 0:
                axes[r, c].set_title(f"{n} slots", fontsize=9)
        if r == 0:
            axes[r, 0].set_title(f"frame (seed {seed})", fontsize=9)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return out
