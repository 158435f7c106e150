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


ABLATIONS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("number of merged slots", (("slots", "4"), ("slots6", "6"), ("slots8", "8"))),
    ("what vs what+where (4 slots)", (("slots_what", "what"), ("slots", "what+where"))),
    ('"where" design', (("slots", "per slot, x100"), ("slots_where_across", "across slots, x10"))),
    ('"where" masks', (("slots", "merged"), ("slots_where_unmerged", "unmerged (8)"))),
    ("merge", (("slots", "cosine"), ("slots_occupied", "occupied + overlap"))),
    ("merge, SOLV fine-tuned", (("solv_finetuned", "cosine"), ("solv_finetuned_occupied", "occupied"),
                               ("solv_oace_finetuned", "OAcE, cosine"), ("solv_oace_finetuned_occupied", "OAcE, occupied"))),
    ("chunk execution", (("slots", "open loop"), ("slots+ensemble", "temporal ensemble"))),
)
"""Ablation panels: (title, ((row, label), ...)); a panel is drawn when two of its rows ran."""


def ablation_plots(encoders: list[dict[str, Any]]) -> str | None:
    """Study A's ablations, one panel each (`ABLATIONS`): success rate and mean reward / 100,
    mean ± std over agents."""
    by = {e["name"]: e for e in encoders}
    panels = [(title, [(label, by[k]) for k, label in items if k in by]) for title, items in ABLATIONS]
    panels = [(title, items) for title, items in panels if len(items) >= 2]
    if not panels:
        return None
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.1 * rows), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (title, items) in zip(axes.flat, panels, strict=False):
        xs = np.arange(len(items))
        for key, colour, offset in (("success", "#4a7", -0.18), ("reward", "#c84", 0.18)):
            scale = 1.0 if key == "success" else 0.01
            means = [e["table"][f"{key}_mean"] * scale for _, e in items]
            stds = [np.nan_to_num(e["table"][f"{key}_std"]) * scale for _, e in items]
            ax.bar(xs + offset, means, 0.34, yerr=stds, capsize=3, color=colour,
                   label="success rate" if key == "success" else "mean reward / 100")
        ax.set_xticks(xs, [label for label, _ in items], fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"ablation: {title}", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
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
