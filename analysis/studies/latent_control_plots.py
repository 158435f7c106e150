"""Figures of the latent-control report (study B), from the results `analysis.studies.latent_control`
computed and the runs they name; each returned as a base64 PNG string (None without data)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis.plots import plt, to_base64
from analysis.replay import open_episode
from recorder.records import FIRST_OBJECT_ID

COLOURS = {"planner": "C0", "rl-latent": "C1", "rl-oracle": "C2", "planner-oracle": "C4", "expert": "C3",
           "random": "C7"}


def outcome_bars(doc: dict[str, Any]) -> str | None:
    """Success (95%, clustered at the seed; none with one seed) and final distance (± std over
    seeds) per row, grouped by object count."""
    counts = doc["counts"]
    if not counts:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    width = 0.8 / len(doc["rows"])
    for j, row in enumerate(doc["rows"]):
        xs, ys, lo, hi, ds, de = [], [], [], [], [], []
        for i, c in enumerate(counts):
            r = c["rows"].get(row) or {}
            if not r.get("episodes"):
                continue
            xs.append(i + (j - len(doc["rows"]) / 2 + 0.5) * width)
            ys.append(r["success_rate"])
            low, high = (np.nan if v is None else v for v in r["success_interval"])
            lo.append(max(0.0, np.nan_to_num(r["success_rate"] - low)))
            hi.append(max(0.0, np.nan_to_num(high - r["success_rate"])))
            ds.append(100 * r["final_distance"])
            de.append(100 * (r["final_distance_std"] or 0.0))
        if xs:
            axes[0].bar(xs, ys, width, yerr=[lo, hi], color=COLOURS.get(row), label=row, capsize=2)
            axes[1].bar(xs, ds, width, yerr=de, color=COLOURS.get(row), label=row, capsize=2)
    for ax, label in zip(axes, ("success (all within 5 cm)", "final mean distance to goal, cm"), strict=True):
        ax.set_xticks(range(len(counts)), [f"{c['n_objects']} obj" for c in counts])
        ax.set_ylabel(label)
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(fontsize=7)
    return to_base64(fig)


def claim_plot(doc: dict[str, Any]) -> str | None:
    """Control quality against the VAE's validation loss, one point per object count and row."""
    counts = [c for c in doc["counts"] if c["vae"]["val_loss"] is not None]
    if not counts:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    for row in doc["rows"]:
        pts = [(c["vae"]["val_loss"], c["rows"][row], c["n_objects"]) for c in counts
               if (c["rows"].get(row) or {}).get("episodes")]
        if not pts:
            continue
        x = [p[0] for p in pts]
        axes[0].plot(x, [p[1]["success_rate"] for p in pts], "o-", color=COLOURS.get(row), label=row)
        axes[1].plot(x, [100 * p[1]["final_distance"] for p in pts], "o-", color=COLOURS.get(row), label=row)
        for xi, p in zip(x, pts, strict=True):
            axes[0].annotate(f"{p[2]}", (xi, p[1]["success_rate"]), fontsize=7)
    axes[0].set_ylabel("success")
    axes[1].set_ylabel("final distance, cm")
    for ax in axes:
        ax.set_xlabel("VAE validation loss (labels: objects)")
    axes[0].legend(fontsize=7)
    return to_base64(fig)


def learning_curves(doc: dict[str, Any]) -> str | None:
    """Final true distance of training episodes per PPO rollout, mean over seeds."""
    counts = [c for c in doc["counts"] if any(c["learning"].values())]
    if not counts:
        return None
    fig, axes = plt.subplots(1, len(counts), figsize=(4.5 * len(counts), 3.2), squeeze=False)
    for ax, c in zip(axes[0], counts, strict=True):
        for row, runs in c["learning"].items():
            for k, rows in enumerate(runs):
                t = [r.get("timesteps") for r in rows]
                y = [100 * r["train/final_distance"] if r.get("train/final_distance") is not None else np.nan for r in rows]
                ax.plot(t, y, color=COLOURS.get(row), alpha=0.8, label=row if k == 0 else None)
        ax.set_title(f"{c['n_objects']} object(s)", fontsize=9)
        ax.set_xlabel("training pushes")
        ax.set_ylabel("final distance of training episodes, cm")
        ax.legend(fontsize=7)
    return to_base64(fig)


def distance_curves(doc: dict[str, Any]) -> str | None:
    """Latent and true distance to the goal at each decision of the planner's episodes (seed 0)."""
    counts = [c for c in doc["counts"] if c["episodes"].get("planner", {}).get("0")]
    if not counts:
        return None
    fig, axes = plt.subplots(2, len(counts), figsize=(4.5 * len(counts), 5.2), squeeze=False)
    for j, c in enumerate(counts):
        for e in c["episodes"]["planner"]["0"][:20]:
            if "latent_distance" in e:
                colour = "C2" if e["success"] else "C3"
                axes[0, j].plot(e["latent_distance"], color=colour, alpha=0.6)
                axes[1, j].plot(100 * np.array(e["true_distance"]), color=colour, alpha=0.6)
        axes[0, j].set_title(f"{c['n_objects']} object(s) (green: success)", fontsize=9)
        axes[0, j].set_ylabel("latent distance")
        axes[1, j].set_ylabel("true mean distance, cm")
        axes[1, j].set_xlabel("decision (push)")
    return to_base64(fig)


def planner_costs(doc: dict[str, Any]) -> str | None:
    """The planner's predicted latent distance after each push against the one reached."""
    pts = [(p, a, c["n_objects"]) for c in doc["counts"] for eps in c["episodes"].get("planner", {}).values()
           for e in eps for p, a in zip(e.get("predicted_distance", []), e.get("achieved_distance", []), strict=False)]
    if not pts:
        return None
    arr = np.array(pts)
    fig, ax = plt.subplots(figsize=(4.5, 4))
    for n in np.unique(arr[:, 2]):
        sel = arr[:, 2] == n
        ax.scatter(arr[sel, 0], arr[sel, 1], s=6, label=f"{int(n)} obj", alpha=0.6)
    hi = float(arr[:, :2].max())
    ax.plot([0, hi], [0, hi], "k--", lw=0.8)
    ax.set_xlabel("predicted latent distance after the push")
    ax.set_ylabel("achieved latent distance")
    ax.legend(fontsize=7)
    return to_base64(fig)


def reconstructions(root: Path, count: dict[str, Any], columns: int = 6) -> str | None:
    """One planner episode: the real mask at each decision, the VAE's reconstruction of it,
    the prediction made at the decision before, and the goal's reconstruction."""
    runs = count["runs"].get("planner") or {}
    if not runs:
        return None
    run = root / runs[min(runs)]
    files = sorted(run.glob("episode_*.mcap"))
    if not files:
        return None
    with open_episode(files[0]) as ep:
        enc = ep.info.encoder
        if not enc:
            return None
        current = list(ep.iter_latents(enc))[:columns]
        predicted = {int(t): lat for t, lat in ep.iter_latents(f"{enc}_predicted")}
        goal = next(iter(ep.iter_latents(f"{enc}_goal")), None)
        times = ep.step_times()
        cam = ep.info.cameras[0].name
        masks = [ep.segmentation(cam, step=int(np.searchsorted(times, t))) for t, _ in current]
    fig, axes = plt.subplots(3, len(current) + 1, figsize=(1.6 * (len(current) + 1), 5.2), squeeze=False)
    prev = None
    for i, (t, lat) in enumerate(current):
        seg = masks[i]
        axes[0, i].imshow(np.zeros((8, 8)) if seg is None else seg >= FIRST_OBJECT_ID, cmap="gray")
        axes[1, i].imshow(lat.reconstruction, cmap="gray", vmin=0, vmax=255)
        if prev is not None and prev in predicted:
            axes[2, i].imshow(predicted[prev].reconstruction, cmap="gray", vmin=0, vmax=255)
        axes[0, i].set_title(f"push {i}", fontsize=8)
        prev = int(t)
    if goal is not None:
        axes[1, -1].imshow(goal[1].reconstruction, cmap="gray", vmin=0, vmax=255)
        axes[1, -1].set_title("goal", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        if not ax.images:  # nothing there: no prediction before the first push, no goal mask
            ax.set_frame_on(False)
    for r, label in enumerate(("mask", "reconstruction", "predicted")):
        axes[r, 0].set_ylabel(label, fontsize=8)
    fig.suptitle(f"{count['n_objects']} object(s): {files[0].name}", fontsize=9)
    return to_base64(fig)
