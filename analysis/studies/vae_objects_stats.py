"""Study B's final losses on the statistics layer: validation losses per frame, clustered by episode.

The evaluate stage of `rolldeck experiment vae-objects` writes, per object count, every
model's loss on each validation frame (`val_losses_path`: binary cross-entropy summed over
pixels and KL summed over latent dimensions, the model in eval mode, as the training run's
validation figure) and each frame's visible object pixels (the true foreground mask's object
pixels at the model's resolution). From that file:

* `val_loss`: the mean over validation frames (pooled: the training run's final `val/loss`),
  design `FRAMES`: the frame is the unit, the validation episode the cluster;
* `val_loss_per_object_pixel`: per validation episode, its frames' total loss over their
  total visible object pixels; the mean over episodes (design `EPISODES`). Raw loss is
  largely an area effect (every visible object pixel costs reconstruction), so the claim
  "more objects, higher loss" is registered on this one; raw loss stands beside it as
  exploratory.

Random levels: the validation episode (top; intervals are the cluster-robust t over
episodes). One VAE per object count and kind (one training seed, `train_seed`): the VAE's
seed-to-seed spread is not measured. Object counts are compared pairwise (larger - smaller,
per kind and metric) unpaired: each count records its own episodes, so scenes differ (Welch
on the two episode-level SEs). All those comparisons are one family (`FAMILY`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from analysis.stats import (
    Design,
    Difference,
    Family,
    Observations,
    estimate_mean,
    unpaired_difference,
)
from analysis.studies.verdicts import MakeTest, design_sentence

FRAMES = Design(levels=("episode", "item"), unit="item")
"""Validation frames within validation episodes, clustered at the episode."""
EPISODES = Design(levels=("episode",), unit="episode")
"""One value per validation episode."""
METRICS = ("val_loss_per_object_pixel", "val_loss")
"""The compared figures, the registered one first."""
FAMILY = "final losses: object counts compared pairwise (larger - smaller), per model, per-pixel and raw loss"
TEST = "unpaired (each count records its own episodes): Welch t on the two episode-clustered SEs"


def val_losses_path(n_objects: int) -> str:
    """The evaluate stage's file of one object count, relative to the experiment folder."""
    return f"eval/val_losses_{n_objects}obj.json"


def read_losses(root: Path, n_objects: int) -> dict[str, Any] | None:
    """The evaluate stage's file of one count, or None (a folder from before the stage)."""
    path = root / val_losses_path(n_objects)
    return json.loads(path.read_text()) if path.is_file() else None


def observations(losses: Mapping[str, Any], model: str, metric: str, *, name: str | None = None) -> Observations:
    """One model's validation `metric` as a tidy table (see the module doc for each metric).

    Args:
        losses: The evaluate stage's file of one count.
        model: The model's name (`mlp_vae_2obj`).
        metric: One of METRICS.
        name: The metric's name in the table ("mlp/val_loss"); default `metric`.
    """
    files = np.array([f for f, _ in losses["frames"]])
    steps = np.array([int(s) for _, s in losses["frames"]], np.int64)
    m = losses["models"][model]
    loss = np.asarray(m["bce"], np.float64) + np.asarray(m["kl"], np.float64)
    if metric == "val_loss":
        return Observations(loss, {"episode": files, "item": steps}, name or metric)
    if metric != "val_loss_per_object_pixel":
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    pixels = np.asarray(losses["object_pixels"], np.float64)
    episodes = sorted(set(files.tolist()))
    ratio = [float(loss[files == e].sum() / pixels[files == e].sum()) if pixels[files == e].sum() > 0 else math.nan
             for e in episodes]
    return Observations(np.array(ratio, np.float64), {"episode": np.array(episodes)}, name or metric)


def estimates(losses: Mapping[str, Any], model: str) -> dict[str, Any]:
    """Each metric's mean with its 95% interval over validation episodes (`Estimate` JSON)."""
    return {metric: estimate_mean(observations(losses, model, metric),
                                  FRAMES if metric == "val_loss" else EPISODES).to_json()
            for metric in METRICS}


def _model(losses: Mapping[str, Any], kind: str) -> str | None:
    return next((name for name, m in losses["models"].items() if m["kind"] == kind), None)


def compare(by_count: Mapping[int, Mapping[str, Any]], a: int, b: int, kind: str, metric: str, *,
            compare_name: str | None = None) -> Difference | None:
    """{a}obj - {b}obj for one kind's `metric` (unpaired); None when either is missing."""
    if a not in by_count or b not in by_count:
        return None
    models = [_model(by_count[n], kind) for n in (a, b)]
    if None in models:
        return None
    name = f"{kind}/{metric}"
    first, second = (observations(by_count[n], m, metric, name=name) for n, m in zip((a, b), models, strict=True))
    return unpaired_difference(first, second, FRAMES if metric == "val_loss" else EPISODES,
                               compare=compare_name or f"{a}obj - {b}obj")


def family(by_count: Mapping[int, Mapping[str, Any]], kinds: list[str], correction: str) -> tuple[Family, list[dict[str, Any]]]:
    """The final-losses family: every pair of counts (larger - smaller) x kind x metric."""
    counts = sorted(by_count)
    tests: list[Difference] = []
    meta: list[dict[str, Any]] = []
    for kind in kinds:
        for metric in METRICS:
            for i, b in enumerate(counts):
                for a in counts[i + 1:]:
                    test = compare(by_count, a, b, kind, metric)
                    if test is not None:
                        tests.append(test)
                        meta.append({"a": f"{b}obj", "b": f"{a}obj", "figure": f"{kind}/{metric}", "kind": kind,
                                     "registered_metric": metric == METRICS[0]})
    return Family(FAMILY, tuple(tests), correction), meta


def hypothesis_tests(by_count: Mapping[int, Mapping[str, Any]]) -> MakeTest:
    """The tests of hypotheses "<a>obj - <b>obj" on "<kind>/<metric>"."""

    def make(compare_name: str, metric: str) -> Difference | None:
        parts = [p.strip() for p in compare_name.split(" - ")]
        kind, _, name = metric.partition("/")
        if len(parts) != 2 or name not in METRICS or not all(p.endswith("obj") and p[:-3].isdigit() for p in parts):
            return None
        return compare(by_count, int(parts[0][:-3]), int(parts[1][:-3]), kind, name, compare_name=compare_name)

    return make


def design(by_count: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """The losses' design in words, with its counts."""
    episodes = sorted({len({f for f, _ in d["frames"]}) for d in by_count.values()}) or [0]
    frames = sorted({len(d["frames"]) for d in by_count.values()}) or [0]
    span = lambda xs: str(xs[0]) if xs[0] == xs[-1] else f"{xs[0]}–{xs[-1]}"  # noqa: E731
    text = design_sentence(
        unit=f"validation frame ({span(frames)} per object count; per-pixel loss: one value per episode)",
        levels=[f"validation episode ({span(episodes)} per count, top: the interval is over episodes)"],
        extra="one VAE per object count and kind (one training seed): the interval is over validation episodes; "
              "the VAE's seed-to-seed spread is not measured")
    return {"unit": "frame", "levels": ["episode"], "episodes": episodes, "frames": frames, "text": text}
