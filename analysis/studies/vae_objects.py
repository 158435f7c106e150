"""Study B's tables and report from a vae-objects experiment folder (`rolldeck experiment vae-objects`).

Every number comes from the files the folder's manifest (`experiment.json`, its
`VAEObjectsLayout`) lists, read back:
frame counts from the frames files and the push runs (replay), losses from the models'
training-run files, latents and true object-to-goal distances from the annotated runs
(replay: `/perception/latent/<model>` and each step's `distance:<object>` reward terms).
Latent distance = Euclidean distance between the posterior means of the current frame
and of the episode's goal frame (the one-step goal episode with the same index).

The validation losses per frame of the evaluate stage (`analysis.studies.vae_objects_stats`:
the design, validation frames clustered by episode, one VAE per count) give each model's
loss and loss per visible object pixel with 95% intervals over validation episodes; the
object counts compared pairwise are one family (the config's `correction`), and the folder's
pre-registered hypotheses get their verdicts (`analysis.studies.verdicts`); everything else
is exploratory. The page is `analysis.studies.vae_objects_html`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.stats import spearmanr

from analysis.errors import AnalysisError
from analysis.formatting import json_safe
from analysis.output_files import replace_files
from analysis.replay import Episode, open_episode, open_run
from analysis.studies import vae_objects_stats as vs
from analysis.studies.manifest import (
    VAE_OBJECTS,
    VAEModel,
    VAEObjectCount,
    VAEObjectsLayout,
    read_layout,
)
from analysis.studies.paired import family_doc, family_rows
from analysis.studies.selection import selection_of
from analysis.studies.verdicts import judge_study, print_hypotheses
from analysis.training_runs import read_training_run
from recorder.records import FIRST_OBJECT_ID

STUDY_VAL_LOSS = {1: 9765.5, 2: 3366.6, 3: 5625.6}
"""Study B's final validation losses (BCE x 76,800 + KL) for 1, 2, 3 objects."""
STUDY_PIXELS = 240 * 320
_KEYS = ("train/loss", "val/loss", "val/bce", "val/kl", "val/active_dims")


def _objects(seg: np.ndarray | None) -> int:
    return 0 if seg is None else int((seg >= FIRST_OBJECT_ID).sum())


def _ordered(models: dict[str, VAEModel]) -> dict[str, VAEModel]:
    """The models of an object count, MLP (the study's) first."""
    return dict(sorted(models.items(), key=lambda kv: (kv[0] != "mlp", kv[0])))


def frame_counts(root: Path, entry: VAEObjectCount) -> dict[str, Any]:
    """Episodes and frames behind one object count (frames file checked against the run)."""
    doc = json.loads((root / entry.frames).read_text())
    run = open_run(root / entry.push)
    lengths, outcomes = {}, []
    for path in run.episode_paths:
        with open_episode(path) as ep:
            lengths[path.name] = ep.num_steps
            if ep.summary is not None:
                outcomes.append((ep.summary.success, ep.summary.reward))
    for split in ("train", "val"):
        for name, step in doc["frames"][split]:
            if not 0 <= step < lengths.get(name, 0):
                raise AnalysisError(f"{entry.frames}: frame {name} step {step} is not in {entry.push}")
    return {"episodes": len(lengths), "val_episodes": doc["val_episodes"],
            "steps_per_episode": sorted(set(lengths.values())), "every": doc["every"],
            "available": doc["available"], "used": {s: len(doc["frames"][s]) for s in ("train", "val")},
            "expert_success_rate": float(np.mean([o[0] for o in outcomes])) if outcomes else None,
            "expert_mean_reward": float(np.mean([o[1] for o in outcomes])) if outcomes else None}


def training(root: Path, model: VAEModel, resolution: int) -> dict[str, Any]:
    """Final metrics and the per-epoch curve of one model, from its training-run file."""
    facts, rows = read_training_run(root / model.training_run)
    final = {k: rows[-1].get(k) for k in _KEYS} if rows else {}
    val = final.get("val/loss")
    return {"epochs": len(rows), "final": final, "train_frames": facts.get("train_frames"),
            "val_frames": facts.get("val_frames"), "params": model.params,
            "val_loss_per_pixel": None if val is None else val / resolution**2,
            "curve": {k: [r.get(k) for r in rows] for k in ("train/loss", "val/loss")}}


def _goal_mean(goal_run: Path, file: str, name: str) -> np.ndarray:
    with open_episode(goal_run / file) as ep:
        latent = ep.latent(name, step=0)
        if latent is None:
            raise AnalysisError(f"{goal_run / file}: no latent {name!r}")
        return latent.mean.astype(np.float64)


def _true_distance(ep: Episode) -> np.ndarray:
    """(T,) mean over objects of the recorded object-to-goal distance (m), per step."""
    return np.array([np.mean([v for k, v in s.reward_terms.items() if k.startswith("distance:")])
                     for s in ep.steps()])


def episode_curves(root: Path, entry: VAEObjectCount) -> list[dict[str, Any]]:
    """Per annotated push episode: times, latent distance to goal per model, true distance,
    and visible object pixels of the goal, first and last frames."""
    latents, goals = root / entry.latents, root / entry.goal_latents
    out = []
    for path in open_run(latents).episode_paths:
        with open_episode(path) as ep, open_episode(goals / path.name) as goal:
            cam = ep.info.cameras[0].name
            curve: dict[str, Any] = {"file": path.name, "index": ep.info.episode_index,
                                     "t": ep.step_times() / 1e9, "true": _true_distance(ep), "latent": {},
                                     "pixels": {"goal": _objects(goal.segmentation(cam, step=0)),
                                                "first": _objects(ep.segmentation(cam, step=0)),
                                                "last": _objects(ep.segmentation(cam, step=ep.num_steps - 1))}}
            for model in _ordered(entry.models).values():
                g = _goal_mean(goals, path.name, model.name)
                means = np.stack([lat.mean for _, lat in ep.iter_latents(model.name)]).astype(np.float64)
                curve["latent"][model.name] = np.linalg.norm(means - g, axis=1)
        out.append(curve)
    return out


def distance_summary(curves: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """Start and end latent distance (mean over episodes), the share of episodes whose
    distance fell, and the mean per-episode Spearman rank correlation with the true distance."""
    if not curves:
        return {"episodes": 0}
    start = np.array([c["latent"][name][0] for c in curves])
    end = np.array([c["latent"][name][-1] for c in curves])
    rho = [spearmanr(c["latent"][name], c["true"]).statistic for c in curves if np.ptp(c["true"]) > 0]
    return {"episodes": len(curves), "start_mean": float(start.mean()), "end_mean": float(end.mean()),
            "end_over_start": float(end.mean() / start.mean()) if start.mean() > 0 else None,
            "decreased_fraction": float(np.mean(end < start)),
            "spearman_true": float(np.nanmean(rho)) if rho else None,
            "true_start_mean": float(np.mean([c["true"][0] for c in curves])),
            "true_end_mean": float(np.mean([c["true"][-1] for c in curves])),
            "decreases": bool(end.mean() < start.mean())}


def compute(root: Path) -> tuple[dict[str, Any], dict[int, list[dict[str, Any]]]]:
    """(results document (what results.json holds), per count the episode curves)."""
    manifest, lay = read_layout(root, VAEObjectsLayout)
    res, counts, curves_by_n = lay.resolution, [], {}
    by_count: dict[int, dict[str, Any]] = {}
    for n, entry in sorted(lay.counts.items()):
        frames = frame_counts(root, entry)
        curves = episode_curves(root, entry)
        curves_by_n[n] = curves
        val = [c for c in curves if c["index"] in frames["val_episodes"]]
        train = [c for c in curves if c["index"] not in frames["val_episodes"]]
        models = {}
        for kind, model in _ordered(entry.models).items():
            models[kind] = {"name": model.name, "latent_dim": model.latent_dim,
                            "checkpoint": model.checkpoint, "training_run": model.training_run,
                            **training(root, model, res),
                            "distance": {"val": distance_summary(val, model.name),
                                         "train": distance_summary(train, model.name)}}
        losses = vs.read_losses(root, n)
        if losses is not None:
            by_count[n] = losses
            for kind, model in entry.models.items():
                models[kind]["validation"] = vs.estimates(losses, model.name)
        pixels = {k: float(np.mean([c["pixels"][k] for c in curves])) for k in ("goal", "first", "last")}
        val_files = [f"{entry.push}/episode_{i:04d}.mcap" for i in frames["val_episodes"]]
        counts.append({"n_objects": n, "runs": entry.runs(), "frames_file": entry.frames, "frames": frames, "models": models,
                       "visible_object_pixels": pixels, "view_episode": (val or curves)[0]["index"],
                       "study_val_loss": STUDY_VAL_LOSS.get(n), "losses_file": vs.val_losses_path(n) if losses else None,
                       "val_object_pixels": float(np.mean(losses["object_pixels"])) if losses else None,
                       "selection": selection_of(manifest.registration, val_files),
                       "study_val_loss_per_pixel": STUDY_VAL_LOSS[n] / STUDY_PIXELS if n in STUDY_VAL_LOSS else None})
    correction = str(manifest.config.get("correction", "holm"))
    kinds = list(dict.fromkeys(k for c in lay.counts.values() for k in _ordered(c.models)))
    family, meta = vs.family(by_count, kinds, correction)
    return {"experiment": VAE_OBJECTS, "config": manifest.config, "code_version": manifest.code_version,
            "stages": manifest.stages_json(), "resolution": res, "study_pixels": STUDY_PIXELS,
            "counts": counts, "design": vs.design(by_count) if by_count else None,
            "registration": manifest.registration.to_json(),
            "families": {"final_losses": family_doc(family)},
            "comparisons": [{**r, "test": vs.TEST} for r in family_rows(family, meta)],
            "hypotheses": judge_study(manifest, vs.hypothesis_tests(by_count), correction=correction,
                                      name="vae-objects pre-registered hypotheses (final losses)")}, curves_by_n


def write_report(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Writes `report.html` and `results.json` into the experiment folder; returns the results."""
    from analysis.studies.vae_objects_html import render_html

    root = Path(root).resolve()
    doc, curves = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(root, doc, curves)})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    """The final losses and the distance trend on the terminal."""
    from analysis.studies.vae_objects_html import fmt as _f

    table = Table(title="vae-objects: final losses and latent distance to the goal (validation episodes)")
    for col in ("obj", "model", "frames", "val loss", "val/px", "study", "distance", "decr.", "rho"):
        table.add_column(col, justify="right")
    for c in doc["counts"]:
        for kind, m in c["models"].items():
            d = m["distance"]["val"]
            table.add_row(str(c["n_objects"]), m["name"], f"{m['train_frames']}/{m['val_frames']}",
                          _f(m["final"].get("val/loss")), _f(m["val_loss_per_pixel"], 4),
                          _f(c["study_val_loss"]) if kind == "mlp" else "-",
                          f"{_f(d.get('start_mean'), 2)} → {_f(d.get('end_mean'), 2)}",
                          _f(d.get("decreased_fraction"), 2), _f(d.get("spearman_true"), 2))
    Console(width=130).print(table)
    print("frames = train/val; study = study B's val loss (240x320 masks); distance = latent distance to the "
          "goal, first -> last step; decr. = share of episodes decreasing; rho = Spearman with true distance")
    print_hypotheses(doc.get("hypotheses"), Console(width=130))
