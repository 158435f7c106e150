"""Figures of the vae-objects report (study B), from the results `analysis.studies.vae_objects`
computed and the annotated runs they link to; each returned as a base64 PNG string."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis.plots import plt, to_base64
from analysis.replay import open_episode
from recorder.records import FIRST_OBJECT_ID


def loss_plot(doc: dict[str, Any]) -> str:
    """Train (dashed) and validation (solid) loss per epoch, every object count, per model."""
    kinds = list(dict.fromkeys(k for c in doc["counts"] for k in c["models"]))
    fig, axes = plt.subplots(1, len(kinds), figsize=(6 * len(kinds), 3.6), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for i, c in enumerate(doc["counts"]):
            curve = c["models"][kind]["curve"]
            x = np.arange(1, len(curve["val/loss"]) + 1)
            ax.plot(x, curve["train/loss"], "--", color=f"C{i}", label=f"{c['n_objects']} obj train")
            ax.plot(x, curve["val/loss"], "-", color=f"C{i}", label=f"{c['n_objects']} obj val")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss (BCE summed over pixels + KL)")
        ax.set_title(f"{kind} VAE", fontsize=10)
        ax.legend(fontsize=7, ncol=2)
    return to_base64(fig)


def reconstructions(root: Path, count: dict[str, Any], columns: int = 5) -> str:
    """Inputs beside reconstructions (both read from the annotated runs): evenly spaced steps
    of one held-out episode, then its goal frame."""
    file = f"episode_{count['view_episode']:04d}.mcap"
    models = list(count["models"].values())
    sources = [root / count["runs"]["latents"] / file] * columns + [root / count["runs"]["goal_latents"] / file]
    rows = 2 * len(models)
    fig, axes = plt.subplots(rows, columns + 1, figsize=(1.6 * (columns + 1), 1.7 * rows), squeeze=False)
    for j, path in enumerate(sources):
        with open_episode(path) as ep:
            step = 0 if j == columns else int(round(j * (ep.num_steps - 1) / max(columns - 1, 1)))
            frame = ep.frame(ep.info.cameras[0].name, step=step)
            for m, model in enumerate(models):
                latent = ep.latent(model["name"], step=step)
                shown = (frame.segmentation >= FIRST_OBJECT_ID) if model["name"].startswith("mlp") else frame.rgb
                recon = None if latent is None else latent.reconstruction
                for r, (img, what) in enumerate(((shown, "input"), (recon, "reconstruction"))):
                    ax = axes[2 * m + r, j]
                    if img is not None:
                        ax.imshow(img, cmap="gray", vmin=0, vmax=255 if what != "input" or img.ndim == 3 else 1)
                    ax.set_xticks([])
                    ax.set_yticks([])
                    if j == 0:
                        ax.set_ylabel(f"{model['name']}\n{what}", fontsize=7)
            axes[0, j].set_title("goal" if j == columns else f"step {step}", fontsize=8)
    fig.suptitle(f"{count['n_objects']} object(s), held-out episode {count['view_episode']}", fontsize=9)
    return to_base64(fig)


def goal_latents(root: Path, count: dict[str, Any]) -> str:
    """The current (first and last step) and goal masks of one held-out episode and their
    MLP latent means side by side."""
    file = f"episode_{count['view_episode']:04d}.mcap"
    name = next(m["name"] for m in count["models"].values() if m["name"].startswith("mlp"))
    shown = {}
    with open_episode(root / count["runs"]["latents"] / file) as ep:
        cam = ep.info.cameras[0].name
        for label, step in (("first step", 0), ("last step", ep.num_steps - 1)):
            shown[label] = (ep.segmentation(cam, step=step), ep.latent(name, step=step))
    with open_episode(root / count["runs"]["goal_latents"] / file) as ep:
        shown["goal"] = (ep.segmentation(ep.info.cameras[0].name, step=0), ep.latent(name, step=0))
    fig, axes = plt.subplots(1, 4, figsize=(12, 2.6), gridspec_kw={"width_ratios": [1, 1, 1, 3]})
    width = 0.8 / len(shown)
    for k, (label, (seg, latent)) in enumerate(shown.items()):
        axes[k].imshow(seg >= FIRST_OBJECT_ID, cmap="gray")
        axes[k].set_title(label, fontsize=8)
        axes[k].set_xticks([])
        axes[k].set_yticks([])
        if latent is not None:
            axes[3].bar(np.arange(len(latent.mean)) + (k - 1) * width, latent.mean, width, label=label)
    axes[3].set_xlabel(f"{name} latent dimension")
    axes[3].set_ylabel("posterior mean")
    axes[3].legend(fontsize=7)
    fig.suptitle(f"{count['n_objects']} object(s), held-out episode {count['view_episode']}: current vs goal",
                 fontsize=9)
    return to_base64(fig)


def distance_plot(doc: dict[str, Any], curves_by_n: dict[int, list[dict[str, Any]]]) -> str:
    """Per object count: latent distance to the goal over time, relative to its first step
    (mean over held-out episodes, thin lines each episode's MLP curve), beside the true one."""
    fig, axes = plt.subplots(1, len(doc["counts"]), figsize=(5 * len(doc["counts"]), 3.4), squeeze=False)
    for ax, count in zip(axes[0], doc["counts"], strict=True):
        val = set(count["frames"]["val_episodes"])
        curves = [c for c in curves_by_n[count["n_objects"]] if c["index"] in val] or curves_by_n[count["n_objects"]]
        steps = min(len(c["t"]) for c in curves)  # push episodes all run to their time limit
        t = curves[0]["t"][:steps]
        for i, model in enumerate(count["models"].values()):
            rel = np.stack([c["latent"][model["name"]][:steps] / max(c["latent"][model["name"]][0], 1e-9)
                            for c in curves])
            if i == 0:
                for r in rel:
                    ax.plot(t, r, color="C0", alpha=0.15, lw=0.8)
            ax.plot(t, rel.mean(0), color=f"C{i}", lw=2, label=f"{model['name']} latent")
        true = np.stack([c["true"][:steps] / max(c["true"][0], 1e-9) for c in curves])
        ax.plot(t, true.mean(0), "k--", lw=1.5, label="true object-goal distance")
        ax.axhline(1.0, color="#999", lw=0.5)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance / distance at step 0")
        ax.set_title(f"{count['n_objects']} object(s), {len(curves)} held-out episode(s)", fontsize=9)
        ax.legend(fontsize=7)
    return to_base64(fig)
