"""Figures of the bc-pour report (study A), from the results `analysis.studies.bc_pour` computed."""

from __future__ import annotations

from typing import Any

import numpy as np

from analysis.plots import plt, to_base64


def outcome_bars(encoders: list[dict[str, Any]], title: str) -> str | None:
    """Success rate and mean reward per encoder: mean ± std over agents, agents as dots."""
    if not encoders:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    names = [e["name"] for e in encoders]
    x = np.arange(len(names))
    for ax, key, per, label in ((axes[0], "success", "success_rate", "success rate"),
                                (axes[1], "reward", "mean_reward", "mean reward (% spheres)")):
        t = [e["table"] for e in encoders]
        ax.bar(x, [v[f"{key}_mean"] for v in t], yerr=[v[f"{key}_std"] for v in t], capsize=4,
               color="#8fb3d9", edgecolor="#345")
        for i, e in enumerate(encoders):
            vals = [s["summary"][per] for s in e["seeds"]]
            ax.scatter(np.full(len(vals), i) + np.linspace(-0.15, 0.15, len(vals)), vals, s=12, color="#222", zorder=3)
        ax.set_xticks(x, names, rotation=20, fontsize=8)
        ax.set_ylabel(label)
        ax.set_title(f"{label}, {title}", fontsize=9)
    return to_base64(fig)


def ablation_plots(encoders: list[dict[str, Any]]) -> str | None:
    """Study A's ablations: slot count (4/6/8, what+where) and what vs what+where (4 slots)."""
    by = {e["name"]: e for e in encoders}
    counts = [(n, by[k]) for n, k in ((4, "slots"), (6, "slots6"), (8, "slots8")) if k in by]
    where = [(k, by[k]) for k in ("slots_what", "slots") if k in by]
    if len(counts) < 2 and len(where) < 2:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, items, xlabel in ((axes[0], counts, "merged slots"), (axes[1], where, "representation")):
        if len(items) < 2:
            ax.set_visible(False)
            continue
        labels = [str(n) if isinstance(n, int) else ("what" if n == "slots_what" else "what+where") for n, _ in items]
        xs = np.arange(len(items))
        for key, colour, offset in (("success", "#4a7", -0.18), ("reward", "#c84", 0.18)):
            scale = 1.0 if key == "success" else 0.01
            means = [e["table"][f"{key}_mean"] * scale for _, e in items]
            stds = [e["table"][f"{key}_std"] * scale for _, e in items]
            ax.bar(xs + offset, means, 0.34, yerr=stds, capsize=3, color=colour,
                   label="success rate" if key == "success" else "mean reward / 100")
        ax.set_xticks(xs, labels)
        ax.set_xlabel(xlabel)
        ax.legend(fontsize=7)
    axes[0].set_title("ablation: number of slots", fontsize=9)
    axes[1].set_title("ablation: what vs what+where (4 slots)", fontsize=9)
    return to_base64(fig)


def reward_histograms(encoders: list[dict[str, Any]]) -> str | None:
    """Distribution of episode rewards per encoder (all agents pooled)."""
    if not encoders:
        return None
    fig, ax = plt.subplots(figsize=(8, 3))
    bins = np.linspace(0, 100, 14)
    for e in encoders:
        rewards = [ep["reward"] for s in e["seeds"] for ep in s["episodes"]]
        ax.hist(rewards, bins=bins, histtype="step", label=e["name"], linewidth=1.4)
    ax.set_xlabel("episode reward (% of spheres in the target)")
    ax.set_ylabel("episodes")
    ax.legend(fontsize=7)
    return to_base64(fig)


def per_scene(encoders: list[dict[str, Any]]) -> str | None:
    """Success per evaluation scene (seed) and encoder: which scenes every encoder fails."""
    if not encoders:
        return None
    seeds = sorted({ep["seed"] for e in encoders for s in e["seeds"] for ep in s["episodes"]})
    if not seeds:
        return None
    col = {s: i for i, s in enumerate(seeds)}
    grid = np.zeros((len(encoders), len(seeds)))
    for r, e in enumerate(encoders):
        counts = np.zeros(len(seeds))
        for s in e["seeds"]:
            for ep in s["episodes"]:
                grid[r, col[ep["seed"]]] += ep["success"]
                counts[col[ep["seed"]]] += 1
        grid[r] /= np.maximum(counts, 1)
    fig, ax = plt.subplots(figsize=(10, 0.4 * len(encoders) + 1.2))
    im = ax.imshow(grid, aspect="auto", cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
    ax.set_yticks(range(len(encoders)), [e["name"] for e in encoders], fontsize=8)
    ax.set_xlabel("evaluation scene (seed order)")
    ax.set_title("fraction of agents succeeding, per scene", fontsize=9)
    fig.colorbar(im, ax=ax)
    return to_base64(fig)


def bc_curves(encoders: list[dict[str, Any]]) -> str | None:
    """BC training and validation loss per epoch (normalised MSE), mean over agents."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    drawn = False
    for e in encoders:
        for ax, key in zip(axes, ("train/loss", "val/loss"), strict=True):
            curves = [[r[key] for r in s["curve"] if isinstance(r.get(key), int | float)] for s in e["seeds"]]
            curves = [c for c in curves if c]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            ax.plot(np.arange(1, n + 1), np.mean([c[:n] for c in curves], axis=0), label=e["name"])
            drawn = True
    if not drawn:
        plt.close(fig)
        return None
    for ax, title in zip(axes, ("BC train loss", "BC validation loss (held-out demos)"), strict=True):
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    return to_base64(fig)
