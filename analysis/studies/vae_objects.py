"""Study B's tables and report from a vae-objects experiment folder (`rolldeck experiment vae-objects`).

Every number comes from the files the folder's manifest (`experiment.json`, its
`VAEObjectsLayout`) lists, read back:
frame counts from the frames files and the push runs (replay), losses from the models'
training-run files, latents and true object-to-goal distances from the annotated runs
(replay: `/perception/latent/<model>` and each step's `distance:<object>` reward terms).
Latent distance = Euclidean distance between the posterior means of the current frame
and of the episode's goal frame (the one-step goal episode with the same index).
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
from analysis.formatting import esc, json_safe
from analysis.output_files import replace_files
from analysis.replay import Episode, open_episode, open_run
from analysis.studies import vae_objects_plots as plots
from analysis.studies.manifest import (
    VAE_OBJECTS,
    VAEModel,
    VAEObjectCount,
    VAEObjectsLayout,
    read_layout,
)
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
        pixels = {k: float(np.mean([c["pixels"][k] for c in curves])) for k in ("goal", "first", "last")}
        counts.append({"n_objects": n, "runs": entry.runs(), "frames_file": entry.frames, "frames": frames, "models": models,
                       "visible_object_pixels": pixels, "view_episode": (val or curves)[0]["index"],
                       "study_val_loss": STUDY_VAL_LOSS.get(n),
                       "study_val_loss_per_pixel": STUDY_VAL_LOSS[n] / STUDY_PIXELS if n in STUDY_VAL_LOSS else None})
    return {"experiment": VAE_OBJECTS, "config": manifest.config, "code_version": manifest.code_version,
            "stages": manifest.stages_json(), "resolution": res, "study_pixels": STUDY_PIXELS,
            "counts": counts}, curves_by_n


# -- the page --------------------------------------------------------------------------------


def _a(path: str, label: str | None = None) -> str:
    return f"<a href='{esc(path)}'>{esc(label or path)}</a>"


def _f(x: Any, digits: int = 1) -> str:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return "-" if x is None else esc(x)
    return f"{x:,.{digits}f}" if isinstance(x, float) else f"{x:,}"


def _tables(root: Path, doc: dict[str, Any]) -> str:
    head = lambda cols: "<tr>" + "".join(f"<th>{esc(c)}</th>" for c in cols) + "</tr>"  # noqa: E731
    frames, losses, dist = [], [], []
    for c in doc["counts"]:
        n, fr, runs = c["n_objects"], c["frames"], c["runs"]
        view = f"rolldeck view {root / runs['latents']} --episode {c['view_episode']}"
        frames.append(
            f"<tr><td>{n}</td><td>{fr['episodes'] - len(fr['val_episodes'])} / {len(fr['val_episodes'])}</td>"
            f"<td>{esc(fr['steps_per_episode'])}</td><td>{fr['every']}</td>"
            f"<td>{fr['available']['train']:,} / {fr['available']['val']:,}</td>"
            f"<td><b>{fr['used']['train']:,} / {fr['used']['val']:,}</b></td>"
            f"<td>{_f(fr['expert_success_rate'], 2)} / {_f(fr['expert_mean_reward'])}</td>"
            f"<td>{_a(runs['push'] + '/')} {_a(c['frames_file'], 'frames file')}</td></tr>")
        for kind, m in c["models"].items():
            fin = m["final"]
            study = c["study_val_loss"] if kind == "mlp" else None
            study_px = c["study_val_loss_per_pixel"] if kind == "mlp" else None
            losses.append(
                f"<tr><td>{n}</td><td>{esc(m['name'])}</td><td>{m['latent_dim']}</td><td>{_f(m['params'])}</td>"
                f"<td>{m['epochs']}</td><td>{_f(m['train_frames'])} / {_f(m['val_frames'])}</td>"
                f"<td>{_f(fin.get('train/loss'))}</td><td><b>{_f(fin.get('val/loss'))}</b></td>"
                f"<td>{_f(fin.get('val/bce'))}</td><td>{_f(fin.get('val/kl'))}</td>"
                f"<td>{_f(fin.get('val/active_dims'), 0)}</td><td>{_f(m['val_loss_per_pixel'], 4)}</td>"
                f"<td>{_f(study)}</td><td>{_f(study_px, 4)}</td>"
                f"<td>{_a(m['checkpoint'], 'checkpoint')} {_a(m['training_run'], 'training run')} "
                f"{_a(runs['push'] + '/', 'frames from')}</td></tr>")
            d = m["distance"]["val"]
            dist.append(
                f"<tr><td>{n}</td><td>{esc(m['name'])}</td><td>{d.get('episodes')}</td>"
                f"<td>{_f(d.get('start_mean'), 2)}</td><td>{_f(d.get('end_mean'), 2)}</td>"
                f"<td>{_f(d.get('end_over_start'), 2)}</td><td>{_f(d.get('decreased_fraction'), 2)}</td>"
                f"<td>{_f(d.get('spearman_true'), 2)}</td>"
                f"<td>{_f(d.get('true_start_mean'), 3)} → {_f(d.get('true_end_mean'), 3)}</td>"
                f"<td>{'yes' if d.get('decreases') else 'no'}</td>"
                f"<td>{_a(runs['latents'] + '/')} {_a(runs['goal_latents'] + '/')}<br><code>{esc(view)}</code></td></tr>")
    pixels = "".join(
        f"<tr><td>{c['n_objects']}</td>" + "".join(f"<td>{_f(c['visible_object_pixels'][k])}</td>"
                                                   for k in ("goal", "first", "last"))
        + f"<td>{_a(c['runs']['push'] + '/')} {_a(c['runs']['goal'] + '/')}</td></tr>" for c in doc["counts"])
    return (
        "<h2>Frames per object count</h2>"
        f"<table>{head(['objects', 'episodes train / val', 'steps per episode', 'every', 'frames available train / val', 'frames used train / val', 'expert success / mean final reward', 'runs'])}{''.join(frames)}</table>"
        "<h2>Final losses</h2>"
        f"<table>{head(['objects', 'model', 'latent', 'parameters', 'epochs', 'frames train / val', 'train loss', 'val loss', 'val BCE', 'val KL', 'active dims', 'val loss / pixel', 'study val loss', 'study / pixel', 'files'])}{''.join(losses)}</table>"
        "<h2>Latent distance to the goal along the push episodes (held-out episodes)</h2>"
        f"<table>{head(['objects', 'model', 'episodes', 'start', 'end', 'end / start', 'share of episodes decreasing', 'Spearman with true distance', 'true distance start → end (m)', 'decreases', 'runs'])}{''.join(dist)}</table>"
        "<h3>Visible object pixels (mean over episodes)</h3>"
        f"<table>{head(['objects', 'goal frame', 'first frame', 'last frame', 'runs'])}{pixels}</table>")


def verdict(doc: dict[str, Any]) -> str:
    """One sentence per model: does the latent distance to the goal fall along the episodes?"""
    parts = []
    kinds = list(dict.fromkeys(k for c in doc["counts"] for k in c["models"]))
    for kind in kinds:
        items = []
        for c in doc["counts"]:
            d = c["models"][kind]["distance"]["val"] if kind in c["models"] else {}
            if d.get("episodes"):
                items.append(f"{c['n_objects']} object(s): {'falls' if d['decreases'] else 'does not fall'}, "
                             f"{_f(d['start_mean'], 2)} → {_f(d['end_mean'], 2)} (lower at the end in "
                             f"{round(d['decreased_fraction'] * d['episodes'])}/{d['episodes']} episodes; "
                             f"Spearman ρ with the true distance {_f(d['spearman_true'], 2)})")
        parts.append(f"{kind} VAE latent distance to the goal — " + "; ".join(items) + ".")
    return " ".join(parts)


_CSS = ("body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}"
        "table{border-collapse:collapse;margin:8px 0 18px;font-size:13px}th,td{border:1px solid #ccc;"
        "padding:3px 8px;text-align:right}th{background:#f0f0f0}td:first-child{text-align:left}"
        "td:last-child{text-align:left}code{background:#f4f4f4;font-size:11px}"
        "img.plot{max-width:100%;display:block;margin:8px 0}.note{color:#555;font-size:13px;max-width:1100px}")


def render_html(root: Path, doc: dict[str, Any], curves_by_n: dict[int, list[dict[str, Any]]]) -> str:
    """The self-contained report page (every image a data: URI; links relative to the folder)."""
    img = lambda b64, alt: f"<img class='plot' alt='{esc(alt)}' src='data:image/png;base64,{b64}'>"  # noqa: E731
    res, cfg = doc["resolution"], doc.get("config") or {}
    order = ("record", "goals", "frames", "train", "annotate", "report")
    stages = "".join(f"<tr><td>{esc(k)}</td><td>{v['seconds']:,.1f}</td><td>{v['runs']}</td></tr>"
                     for k, v in sorted(doc["stages"].items(), key=lambda kv: (kv[0] not in order,
                                        order.index(kv[0]) if kv[0] in order else 0, kv[0])))
    total = sum(v["seconds"] for v in doc["stages"].values())
    recon = "".join(img(plots.reconstructions(root, c), f"reconstructions {c['n_objects']}") for c in doc["counts"])
    goals = "".join(img(plots.goal_latents(root, c), f"current vs goal {c['n_objects']}") for c in doc["counts"])
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>vae-objects: {esc(root.name)}</title>"
        f"<style>{_CSS}</style></head><body><h1>Study B: VAE state abstraction, 1–3 objects (push)</h1>"
        f"<p class='note'>{esc(str(root))}: {esc(cfg.get('preset', ''))} preset, {cfg.get('episodes')} expert push "
        f"episodes per object count, top camera {res}×{res}. The MLP VAE is study B's (Dense 512 → latent 7n → "
        f"Dense 512 → sigmoid; loss BCE summed over pixels + KL, β = 1; Adam, batch {cfg.get('batch_size')}) on "
        f"{res}×{res} foreground masks (object pixels of the true segmentation) instead of the study's 240×320: "
        f"at 76,800 inputs the model has 78.7 M parameters, which 30 epochs on 2 CPU cores cannot train in "
        f"minutes; {res}×{res} keeps the objects a few pixels wide. The conv VAE (RGB, latent 7n) is a baseline "
        f"the study did not have. Learning rate: warm-up, then decay to lr/10 (the study: Keras' constant 1e-3). "
        f"Every object count trains and validates on the <b>same number of frames</b> (whole episodes held out); "
        f"the study did not control this, so its comparison across counts mixes dataset size with difficulty.</p>"
        f"{_tables(root, doc)}"
        f"<p class='note'>Study B's final validation losses were 9,765.5 / 3,366.6 / 5,625.6 for 1 / 2 / 3 objects "
        f"on 240×320 masks; ours use {res}×{res} masks, so absolute values differ (a sum over "
        f"{res * res:,} instead of 76,800 pixels, and smaller objects). The per-pixel columns put both on one "
        f"scale, which still depends on how much of the image the objects cover. Goal frames are one-step "
        f"episodes of the goal arrangement (objects at goal_xy, yaw 0) with the arm swung out of view, so they "
        f"show every object; in push frames the arm hides objects it is above (the last frame has the hand "
        f"over the last-pushed object), which keeps the distance at the end above zero — see the visible "
        f"pixel table.</p>"
        f"<h2>Training and validation loss</h2>{img(plots.loss_plot(doc), 'loss per epoch')}"
        f"<h2>Latent distance to the goal over time</h2><p class='note'>Held-out episodes: {esc(verdict(doc))}</p>"
        f"{img(plots.distance_plot(doc, curves_by_n), 'latent distance')}"
        f"<h2>Reconstructions beside inputs</h2>{recon}<h2>Current vs goal latents</h2>{goals}"
        f"<h2>Stage timings</h2><table><tr><th>stage</th><th>seconds</th><th>runs</th></tr>{stages}"
        f"<tr><td>total</td><td>{total:,.1f}</td><td></td></tr></table><p class='note'>Wall-clock seconds of "
        "every run of each stage, summed (a rerun adds its own); the report stage is timed after the page is "
        "written, so this page shows the previous runs' report time. CPU contention from other jobs inflates "
        "them, the PyTorch training most.</p>"
        "<p class='note'>Open an episode with the <code>rolldeck view</code> command beside its row (the viewer "
        "cannot be opened at an episode from a link); folder links open the run's files. Every number is in "
        "results.json.</p></body></html>")


def write_report(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Writes `report.html` and `results.json` into the experiment folder; returns the results."""
    root = Path(root).resolve()
    doc, curves = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(root, doc, curves)})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    """The final losses and the distance trend on the terminal."""
    table = Table(title="vae-objects: final losses and latent distance to the goal (held-out episodes)")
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
