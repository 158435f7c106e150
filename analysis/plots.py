"""Report figures (matplotlib, Agg backend), each returned as a base64 PNG string.

Every function takes figures already computed from recordings (`metrics.json` content or
evaluated episodes) and returns None when there is nothing to plot.
"""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from recorder.records import AFFORDANCES  # noqa: E402

_SEG_LABELS = {
    "ari": "ARI (all pixels)",
    "fg_ari": "FG-ARI (robot + objects, ids >= 2)",
    "object_fg_ari": "object FG-ARI (ids >= 3)",
    "miou": "mIoU (objects, Hungarian)",
}


def to_base64(fig: Figure) -> str:
    """Renders and closes a figure; returns the PNG as base64 text."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _short(path: str) -> str:
    p = Path(path)
    return f"{p.parent.name}/{p.name}" if p.parent.name else p.name


def outcome_bars(runs: list[dict[str, Any]]) -> str | None:
    """Success rate (Wilson 95%) and mean reward (t 95%) per run."""
    if not runs:
        return None
    names = [_short(r["path"]) for r in runs]
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.4 * len(runs) + 3), 3.2))
    x = np.arange(len(runs))
    for ax, key, ci, title in (
        (axes[0], "success_rate", "success_ci95", "success rate (Wilson 95%)"),
        (axes[1], "mean_reward", "reward_ci95", "mean reward (t 95%)"),
    ):
        vals = np.array([r["policy_summary"][key] for r in runs], np.float64)
        lo = np.array([r["policy_summary"][ci][0] for r in runs], np.float64)
        hi = np.array([r["policy_summary"][ci][1] for r in runs], np.float64)
        err = np.clip(np.nan_to_num(np.vstack([vals - lo, hi - vals]), nan=0.0), 0.0, None)
        ax.bar(x, np.nan_to_num(vals), yerr=err, capsize=4, color="#4c72b0")
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
    return to_base64(fig)


def reward_per_episode(episodes: list[dict[str, Any]]) -> str | None:
    """Final reward of every episode, grouped by run, failures marked."""
    if not episodes:
        return None
    runs = sorted({e["run"] for e in episodes})
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(runs) + 3), 3.2))
    for i, run in enumerate(runs):
        eps = [e for e in episodes if e["run"] == run]
        jitter = np.linspace(-0.25, 0.25, len(eps)) if len(eps) > 1 else np.zeros(1)
        for j, e in zip(jitter, eps, strict=True):
            ok = e["episode"]["success"]
            ax.scatter(i + j, e["episode"]["reward"], c="#55a868" if ok else "#c44e52", s=18)
    ax.set_xticks(range(len(runs)), [Path(r).name for r in runs], rotation=30, ha="right")
    ax.set_ylabel("reward")
    ax.set_title("reward per episode (green success, red failure)", fontsize=10)
    return to_base64(fig)


def segmentation_over_time(episodes: list[dict[str, Any]]) -> str | None:
    """ARI, FG-ARI, object FG-ARI and mIoU against simulation time, one line per episode."""
    segs = [(e, e["segmentation"]) for e in episodes if e.get("segmentation")]
    if not segs:
        return None
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.0), sharey=True)
    for ax, (key, label) in zip(axes, _SEG_LABELS.items(), strict=True):
        for e, s in segs[:30]:
            ax.plot(s["series"]["t"], s["series"][key], lw=0.8, alpha=0.7, label=_short(e["path"]))
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("sim time (s)")
        ax.set_ylim(-0.05, 1.05)
    if len(segs) <= 8:
        axes[-1].legend(fontsize=6)
    return to_base64(fig)


def segmentation_per_episode(episodes: list[dict[str, Any]]) -> str | None:
    """Mean object FG-ARI, FG-ARI and mIoU of every episode."""
    segs = [e for e in episodes if e.get("segmentation")]
    if not segs:
        return None
    fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(segs) + 3), 3.2))
    x = np.arange(len(segs))
    for k, key in enumerate(("object_fg_ari", "fg_ari", "miou")):
        vals = [e["segmentation"][key] for e in segs]
        ax.bar(x + (k - 1) * 0.27, np.nan_to_num(vals), width=0.27, label=_SEG_LABELS[key])
    ax.set_xticks(x, [_short(e["path"]) for e in segs], rotation=60, ha="right", fontsize=6)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    return to_base64(fig)


def affordance_f1(runs: list[dict[str, Any]]) -> str | None:
    """Per-affordance F1 bars, one colour per run (undefined F1 drawn as missing)."""
    scored = [r for r in runs if r.get("affordance")]
    if not scored:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.2))
    width = 0.8 / len(scored)
    x = np.arange(len(AFFORDANCES))
    for k, r in enumerate(scored):
        f1 = np.array([np.nan if v is None else v for v in r["affordance"]["f1"]], np.float64)
        ax.bar(x + k * width - 0.4 + width / 2, np.nan_to_num(f1), width, label=_short(r["path"]))
        for xi, v in zip(x, f1, strict=True):
            if np.isnan(v):
                ax.text(xi + k * width - 0.4 + width / 2, 0.02, "n/a", ha="center", fontsize=6)
    ax.set_xticks(x, AFFORDANCES)
    ax.set_ylim(0, 1.05)
    ax.set_title("per-affordance F1", fontsize=10)
    ax.legend(fontsize=7)
    return to_base64(fig)


def confusion_matrices(run: dict[str, Any]) -> str | None:
    """The five per-label 2x2 confusion matrices of one run."""
    aff = run.get("affordance")
    if not aff:
        return None
    cm = np.asarray(aff["confusion"])
    fig, axes = plt.subplots(1, len(AFFORDANCES), figsize=(12, 2.6))
    for ax, label, m in zip(axes, AFFORDANCES, cm, strict=True):
        ax.imshow(m, cmap="Blues")
        for i in range(2):
            for j in range(2):
                ax.text(j, i, str(m[i, j]), ha="center", va="center", fontsize=9)
        ax.set_xticks([0, 1], ["pred 0", "pred 1"], fontsize=7)
        ax.set_yticks([0, 1], ["true 0", "true 1"], fontsize=7)
        ax.set_title(label, fontsize=9)
    return to_base64(fig)


def _pca2(x: np.ndarray) -> np.ndarray:
    x = x - x.mean(axis=0, keepdims=True)
    if x.shape[1] < 2:
        return np.hstack([x, np.zeros_like(x)])
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    return x @ vt[:2].T


def latent_pca(points: list[tuple[np.ndarray, bool, str]], title: str) -> str | None:
    """2-D PCA of latent vectors, coloured by the success of their episode.

    Args:
        points: (vectors (N, L), episode success, episode label) per episode.
        title: Figure title.
    """
    points = [p for p in points if len(p[0])]
    if not points or sum(len(p[0]) for p in points) < 3:
        return None
    allx = np.vstack([p[0] for p in points])
    y = _pca2(allx)
    fig, ax = plt.subplots(figsize=(4.5, 3.8))
    start = 0
    for vecs, ok, _ in points:
        seg = y[start : start + len(vecs)]
        start += len(vecs)
        ax.scatter(seg[:, 0], seg[:, 1], s=8, c="#55a868" if ok else "#c44e52", alpha=0.6)
    ax.set_title(f"{title} (PCA; green success, red failure)", fontsize=9)
    return to_base64(fig)


def training_curves(logs: dict[str, list[dict[str, Any]]]) -> str | None:
    """Numeric columns of training logs against their epoch or step.

    Args:
        logs: Log file name -> rows (dicts with `epoch` or `step` and numeric values).
    """
    if not logs:
        return None
    fig, axes = plt.subplots(1, len(logs), figsize=(5 * len(logs), 3.2), squeeze=False)
    for ax, (name, rows) in zip(axes[0], logs.items(), strict=True):
        xkey = "epoch" if "epoch" in rows[0] else "step"
        keys = sorted(
            {k for r in rows for k, v in r.items() if k != xkey and isinstance(v, int | float)}
        )
        for k in keys[:8]:
            pts = [(r[xkey], r[k]) for r in rows if isinstance(r.get(k), int | float)]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=k)
        ax.set_xlabel(xkey)
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7)
    return to_base64(fig)
