"""The affordance report's figures, drawn from the annotated recordings and the heads' predictions.

`episode_strip`: for a test episode, its first, middle and last item frames: the RGB, the
spatial binder's 8 slots, the same merged to 4 (the recorded assignment), and the acted-on
slot's affordances at its centroid: predicted by a head (names above its tuned threshold)
against the true ones.

`iterations_figure`: the slot-iterations ablation as the thesis's Figure 43 draws it:
accuracy and F1 against binding iterations, one line per configuration.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.imaging import slot_centroids, tint  # noqa: E402
from analysis.plots import to_base64  # noqa: E402
from analysis.replay import open_episode  # noqa: E402


def _names(labels: list[str], vector: Any) -> str:
    picked = [name for name, on in zip(labels, vector, strict=True) if on]
    return ", ".join(picked) or "none"


def episode_strip(run_dir: Path, items: list[dict[str, Any]], decisions: np.ndarray, labels: list[str],
                  title: str) -> str | None:
    """PNG (base64) of one episode's first, middle and last positive items (rows: RGB, 8
    slots, merged 4), with predicted / true affordance names; None without items."""
    positive = [i for i, it in enumerate(items) if sum(it["target"])]
    if not positive:
        return None
    episode = items[positive[0]]["episode"]
    mine = [i for i in positive if items[i]["episode"] == episode]
    picks = sorted({mine[0], mine[len(mine) // 2], mine[-1]}, key=lambda i: items[i]["step"])
    fig, axes = plt.subplots(3, len(picks), figsize=(3.2 * len(picks), 9.6), squeeze=False)
    with open_episode(run_dir / episode) as ep:
        for col, i in enumerate(picks):
            item = items[i]
            rgb = ep.frame("close", step=item["step"]).rgb
            slots = ep.slots(step=item["step"])
            hard = slots.masks.argmax(axis=0)
            merged = slots.assignment[hard] if slots.assignment is not None else hard
            for row, image in enumerate((rgb, tint(rgb, hard, alpha=0.6), tint(rgb, merged, alpha=0.6))):
                ax = axes[row, col]
                ax.imshow(image)
                ax.set_xticks([])
                ax.set_yticks([])
            for slot, x, y, _ in slot_centroids(slots.masks.astype(np.float32) / 255.0):
                if slot == item["slot"]:
                    axes[1, col].plot(x, y, "w*", markersize=12, markeredgecolor="k")
                    axes[1, col].text(x, y + 4, f"pred: {_names(labels, decisions[i])}\ntrue: "
                                      f"{_names(labels, item['target'])}", color="w", fontsize=7, ha="center",
                                      va="top", bbox={"facecolor": "black", "alpha": 0.6, "pad": 1})
            axes[0, col].set_title(f"step {item['step']} ({item['kind']})", fontsize=9)
    axes[0, 0].set_ylabel("RGB")
    axes[1, 0].set_ylabel("8 slots (acted-on: *)")
    axes[2, 0].set_ylabel("merged to 4")
    fig.suptitle(f"{title}: {episode}", fontsize=10)
    return to_base64(fig)


def iterations_figure(ablation: dict[str, Any], rows: tuple[str, ...]) -> str | None:
    """PNG (base64): test accuracy and F1 (tuned, mean +- std over seeds) against binding
    iterations for each row; None without counts."""
    counts = sorted(ablation, key=int)
    if not counts:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    x = [int(n) for n in counts]
    for ax, key, title in ((axes[0], "accuracy", "accuracy"), (axes[1], "f1", "macro F1")):
        for row in rows:
            s = [ablation[n]["rows"][row]["summary"]["tuned"][key] for n in counts]
            ax.errorbar(x, [v["mean"] for v in s], yerr=[v["std"] for v in s], marker="o", capsize=3, label=row)
        ax.set_xticks(x)
        ax.set_xlabel("slot-binding iterations")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle("video split, tuned thresholds, mean \u00b1 std over seeds", fontsize=9)
    fig.tight_layout()
    return to_base64(fig)
