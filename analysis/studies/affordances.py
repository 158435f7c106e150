"""The affordance study's report (Table 23's form), recomputed from an experiment folder's files.

Inputs: the Algorithm-3 items (`datasets/pairs_<split>.json`, themselves recomputed from the
annotated recordings by `analysis.studies.affordance_pairs`), every head's validation and
test probabilities (`eval/<split>_predictions.mcap`), and, for the linear probes, the
rows' slot vectors read from the annotated recordings.

Per split, row and seed: a decision threshold per affordance tuned on validation to
maximise that head's F1 (as the thesis did), and the fixed 0.5 beside it; on test, macro
recall, precision, F1 over the five affordances, accuracy (the fraction of the item x
affordance decisions that are right), and per-affordance F1. Rows give mean +- std over
seeds and a 95% t interval. Rows sharing items (SOLV's three and the random-CNN floor) are
compared pairwise on the same test items: per item, the accuracy of its five decisions
averaged over seeds (paired t interval) and whether all five are right for the majority of
seeds (exact McNemar), Holm-adjusted within each pair.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy import stats

from analysis.compare_stats import judge, paired_success, paired_values
from analysis.formatting import esc, json_safe
from analysis.metrics.segmentation import (
    mean_best_overlap,
    segmentation_scores,
    video_object_fg_ari,
)
from analysis.output_files import replace_files
from analysis.replay import open_episode
from analysis.studies import affordance_pairs as pairs_lib
from analysis.studies.manifest import AffordancesLayout, read_layout
from analysis.training_runs import read_prediction_run

THRESHOLDS = np.round(np.arange(0.05, 0.951, 0.05), 2)
"""Candidate decision thresholds tuned on validation."""
COMPARED = (("oace", "temporal"), ("spatial", "oace"), ("spatial", "temporal"), ("random_cnn", "spatial"))
"""(A, B) row pairs compared on the same items: difference = B - A."""


def scores(targets: np.ndarray, decisions: np.ndarray) -> dict[str, Any]:
    """Macro recall, precision, F1, accuracy and per-label F1 of (N, L) 0/1 decisions."""
    t, d = targets.astype(bool), decisions.astype(bool)
    tp = (t & d).sum(0).astype(float)
    precision = np.divide(tp, d.sum(0), out=np.zeros_like(tp), where=d.sum(0) > 0)
    recall = np.divide(tp, t.sum(0), out=np.zeros_like(tp), where=t.sum(0) > 0)
    f1 = np.divide(2 * precision * recall, precision + recall, out=np.zeros_like(tp), where=precision + recall > 0)
    return {"recall": float(recall.mean()), "precision": float(precision.mean()), "f1": float(f1.mean()),
            "accuracy": float((t == d).mean()), "per_label_f1": f1.tolist()}


def tune(targets: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
    """(L,) per-label thresholds maximising each label's F1 on validation (ties: nearest 0.5)."""
    out = np.full(targets.shape[1], 0.5)
    for j in range(targets.shape[1]):
        best = -1.0
        for th in sorted(THRESHOLDS, key=lambda x: abs(x - 0.5)):
            f1 = scores(targets[:, j : j + 1], probabilities[:, j : j + 1] > th)["f1"]
            if f1 > best + 1e-12:
                best, out[j] = f1, th
    return out


def _interval(values: list[float]) -> tuple[float, float, float, float]:
    x = np.asarray(values, float)
    mean = float(x.mean())
    sd = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    half = float(stats.t.ppf(0.975, len(x) - 1) * sd / math.sqrt(len(x))) if len(x) > 1 else math.nan
    return mean, sd, mean - half, mean + half


def split_tables(pairs: dict[str, Any], messages: list[dict[str, Any]],
                 rows_of: tuple[str, ...] = AffordancesLayout.ROWS) -> dict[str, Any]:
    """Per row: per-seed scores (tuned and 0.5), their summaries, and the per-item outcomes."""
    by: dict[tuple[str, int, str], np.ndarray] = {
        (m["row"], int(m["seed"]), m["part"]): np.asarray(m["probabilities"], float) for m in messages}
    rows: dict[str, Any] = {}
    for row in rows_of:
        items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
        val_t = np.array([it["target"] for it in items["val"]], int)
        test_t = np.array([it["target"] for it in items["test"]], int)
        seeds = sorted({s for r, s, _ in by if r == row})
        per_seed, correct = [], []
        for s in seeds:
            th = tune(val_t, by[row, s, "val"])
            test_p = by[row, s, "test"]
            decisions = test_p > th
            per_seed.append({"seed": s, "thresholds": th.tolist(), "tuned": scores(test_t, decisions),
                             "fixed": scores(test_t, test_p > 0.5)})
            correct.append(decisions == test_t.astype(bool))
        summary = {}
        for mode in ("tuned", "fixed"):
            summary[mode] = {}
            for key in ("recall", "precision", "f1", "accuracy"):
                mean, sd, low, high = _interval([p[mode][key] for p in per_seed])
                summary[mode][key] = {"mean": mean, "std": sd, "low": low, "high": high}
            summary[mode]["per_label_f1"] = np.mean([p[mode]["per_label_f1"] for p in per_seed], axis=0).tolist()
        stacked = np.stack(correct) if correct else np.zeros((0, len(test_t), 5), bool)
        rows[row] = {"family": pairs_lib.ROW_FAMILY[row], "seeds": per_seed, "summary": summary,
                     "n_train": len(items["train"]), "n_val": len(items["val"]), "n_test": len(test_t),
                     "item_accuracy": stacked.mean(axis=(0, 2)).tolist(),
                     "item_exact": (stacked.all(axis=2).mean(axis=0) > 0.5).tolist()}
    comparisons = []
    for a, b in COMPARED:
        if a not in rows or b not in rows:
            continue
        ra, rb = rows[a], rows[b]
        if ra["family"] != rb["family"] or ra["n_test"] < 2:
            continue
        s = paired_success(np.array(ra["item_exact"]), np.array(rb["item_exact"]), "all_five_right")
        v = paired_values(np.array(ra["item_accuracy"]), np.array(rb["item_accuracy"]), "item_accuracy")
        s.better = v.better = 1
        for c in judge([s, v]):
            comparisons.append({"a": a, "b": b, "figure": c.figure, "n": c.n, "mean_a": c.a, "mean_b": c.b,
                                "diff": c.diff, "low": c.low, "high": c.high, "p_holm": c.p_holm,
                                "verdict": c.verdict})
    return {"rows": rows, "comparisons": comparisons}


def linear_probes(root: Path, lay: AffordancesLayout, pairs: dict[str, Any]) -> dict[str, Any]:
    """A logistic-regression probe per affordance on each frozen row (tuned thresholds)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    out = {}
    for row in AffordancesLayout.ROWS:
        items = pairs["families"][pairs_lib.ROW_FAMILY[row]]
        annotated = {role: root / path for role, path in lay.annotated.items()}
        x = {part: pairs_lib.item_vectors(annotated, items[part], row) for part in ("train", "val", "test")}
        y = {part: np.array([it["target"] for it in items[part]], int) for part in x}
        scaler = StandardScaler().fit(x["train"])
        probs = {part: np.zeros(y[part].shape) for part in ("val", "test")}
        for j in range(y["train"].shape[1]):
            if len(set(y["train"][:, j])) < 2:
                for part in probs:
                    probs[part][:, j] = float(y["train"][0, j])
                continue
            clf = LogisticRegression(max_iter=2000, C=1.0).fit(scaler.transform(x["train"]), y["train"][:, j])
            for part in probs:
                probs[part][:, j] = clf.predict_proba(scaler.transform(x[part]))[:, 1]
        th = tune(y["val"], probs["val"])
        out[row] = {"tuned": scores(y["test"], probs["test"] > th), "fixed": scores(y["test"], probs["test"] > 0.5)}
    return out


CLIP = 5
"""Frames per clip of the video FG-ARI."""


SEGMENTATION_KEYS = ("object_fg_ari", "multi_object_fg_ari", "miou", "mbo", "video_object_fg_ari")


def segmentation(annotated: dict[str, Path], entries: list[list[str]], every: int,
                 families: tuple[str, ...] = tuple(pairs_lib.FAMILIES)) -> dict[str, Any]:
    """Segmentation of some episodes (role, file) by each mask family, from the annotated
    recordings (`annotated`: role -> folder): object FG-ARI (all frames, and frames with 2+
    objects), mIoU and mBO per frame (every `every`-th step), video object FG-ARI over clips
    of CLIP consecutive steps (slot ids must stay on their object)."""
    out: dict[str, dict[str, list[float]]] = {f: {k: [] for k in SEGMENTATION_KEYS} for f in families}
    for role, name in entries:
        with open_episode(annotated[role] / name) as ep:
            segs = [f.segmentation for _, f in ep.iter_frames("close")]
            for family in families:
                variant = pairs_lib.FAMILIES[family]
                masks = [s.masks.astype(np.float32) / 255.0 for _, s in ep.iter_slots(variant)]
                n = min(len(masks), len(segs))
                for i in range(0, n, every):
                    frame = segmentation_scores(segs[i], masks[i])
                    for key in ("object_fg_ari", "multi_object_fg_ari", "miou"):
                        out[family][key].append(frame[key])
                    out[family]["mbo"].append(mean_best_overlap(segs[i], masks[i]))
                for i in range(0, n - CLIP + 1, CLIP):
                    out[family]["video_object_fg_ari"].append(
                        video_object_fg_ari(np.stack(segs[i : i + CLIP]), np.stack(masks[i : i + CLIP])))
    return {family: {k: {"mean": float(np.nanmean(v)) if np.isfinite(v).any() else math.nan,
                         "n": int(np.isfinite(v).sum())} for k, v in figures.items()}
            for family, figures in out.items()}


def compute(root: Path) -> dict[str, Any]:
    manifest, lay = read_layout(root, AffordancesLayout)
    doc: dict[str, Any] = {"experiment": manifest.experiment, "config": manifest.config,
                           "stages": manifest.stages_json(), "splits": {}}
    splits = json.loads((root / lay.splits).read_text())
    every = int(manifest.config.get("pair_every", 1))
    annotated = {role: root / path for role, path in lay.annotated.items()}
    doc["segmentation"] = segmentation(annotated, splits["video"]["test"], every)
    for split in AffordancesLayout.SPLITS:
        pairs = json.loads((root / lay.pairs[split]).read_text())
        facts, messages = read_prediction_run(root / lay.predictions[split])
        tables = split_tables(pairs, messages)
        tables["linear_probe"] = linear_probes(root, lay, pairs)
        tables["labels"] = pairs["labels"]
        doc["splits"][split] = tables
    doc["iterations"] = iteration_tables(root, lay, splits, every)
    return doc


def iteration_tables(root: Path, lay: AffordancesLayout, splits: dict[str, Any], every: int) -> dict[str, Any]:
    """The slot-iterations ablation: per count, SOLV's rows on the video split (tuned
    thresholds) and the spatial masks' segmentation of the test episodes."""
    out: dict[str, Any] = {}
    for n, files in sorted(lay.iterations.items()):
        if not (root / files["predictions"]).is_file():
            continue
        pairs = json.loads((root / files["pairs"]).read_text())
        _, messages = read_prediction_run(root / files["predictions"])
        tables = split_tables(pairs, messages, AffordancesLayout.ITERATION_ROWS)
        out[str(n)] = {"rows": {row: {"summary": t["summary"], "n_test": t["n_test"]} for row, t in tables["rows"].items()},
                       "segmentation": segmentation({"video": root / files["annotated"]}, splits["video"]["test"],
                                                    every, ("solv",))["solv"]}
    return out


def figures(root: Path, doc: dict[str, Any]) -> dict[str, str]:
    """Per split, the strip of one test episode with the temporal row's seed-0 head's names."""
    from analysis.studies.affordances_plots import episode_strip

    _, lay = read_layout(root, AffordancesLayout)
    out = {}
    for split in doc["splits"]:
        items = json.loads((root / lay.pairs[split]).read_text())["families"]["solv"]["test"]
        _, messages = read_prediction_run(root / lay.predictions[split])
        probs = next((np.asarray(m["probabilities"]) for m in messages
                      if m["row"] == "temporal" and m["seed"] == 0 and m["part"] == "test"), None)
        seeds = doc["splits"][split]["rows"]["temporal"]["seeds"]
        if probs is None or not items or not seeds:
            continue
        decisions = probs > np.asarray(seeds[0]["thresholds"])
        role = items[0]["role"]
        png = episode_strip(root / lay.annotated[role], [it for it in items if it["role"] == role],
                            decisions[[i for i, it in enumerate(items) if it["role"] == role]],
                            doc["splits"][split]["labels"], f"{SPLIT_NAMES[split]}, temporal row (seed 0)")
        if png:
            out[split] = png
    return out


SEG_NAMES = {"object_fg_ari": "object FG-ARI", "multi_object_fg_ari": "object FG-ARI, frames with 2+ objects",
             "miou": "mIoU", "mbo": "mBO", "video_object_fg_ari": "video object FG-ARI (clips of 5)"}


def _seg_cell(seg: dict[str, Any], key: str) -> str:
    return f"<td>{seg[key]['mean']:.3f} <small>(n {seg[key]['n']})</small></td>"


def iterations_html(ablation: dict[str, Any]) -> list[str]:
    """The slot-iterations section: F1 and accuracy of SOLV's rows per binding-iteration
    count (tuned thresholds, mean +- std over seeds), the spatial masks' segmentation, and
    the figure of `affordances_plots.iterations_figure`."""
    from analysis.studies.affordances_plots import iterations_figure

    if not ablation:
        return []
    counts = sorted(ablation, key=int)
    rows = AffordancesLayout.ITERATION_ROWS
    parts = ["<h2>slot-iterations ablation (the thesis's Figure 43): video split, the spatial binder run with "
             "1-5 binding iterations at inference, SOLV's rows retrained per count</h2><table><tr><th>iterations</th>"
             + "".join(f"<th>{esc(r)} F1</th><th>{esc(r)} accuracy</th>" for r in rows)
             + "<th>object FG-ARI (2+ objects)</th><th>mIoU</th></tr>"]
    for n in counts:
        a = ablation[n]
        cells = "".join(f"<td>{a['rows'][r]['summary']['tuned'][k]['mean']:.3f} &plusmn; "
                        f"{a['rows'][r]['summary']['tuned'][k]['std']:.3f}</td>" for r in rows for k in ("f1", "accuracy"))
        seg = a["segmentation"]
        parts.append(f"<tr><td>{esc(n)}</td>{cells}{_seg_cell(seg, 'multi_object_fg_ari')}{_seg_cell(seg, 'miou')}</tr>")
    parts.append("</table>")
    png = iterations_figure(ablation, rows)
    if png:
        parts.append(f"<p><img alt='slot iterations' src='data:image/png;base64,{png}'></p>")
    return parts


def _cell(s: dict[str, float]) -> str:
    return f"{s['mean']:.3f} &plusmn; {s['std']:.3f} <small>[{s['low']:.3f}, {s['high']:.3f}]</small>"


NAMES = {"temporal": "temporal (SOLV binder, the thesis's \u201cGT\u201d)", "oace": "OAcE_SOLV",
         "spatial": "spatial (SOLV, self-supervised)", "supervised": "mask-supervised slots (upper bound)",
         "random_cnn": "random CNN pooled per mask (floor)"}
SPLIT_NAMES = {"video": "video-based split (by episode)", "object": "object-based split (set A kinds train, unseen set B test)"}


def render_html(doc: dict[str, Any], pictures: dict[str, str] | None = None) -> str:
    parts = ["<!doctype html><meta charset='utf-8'><title>affordances</title>",
             "<style>body{font-family:sans-serif;margin:2em;max-width:80em} table{border-collapse:collapse;margin:1em 0}"
             "td,th{border:1px solid #ccc;padding:.3em .6em;text-align:right} th{background:#eee}"
             "td:first-child{text-align:left}</style><body>",
             "<h1>Affordance categorization (study A, Table 23's form) on rolldeck's action videos</h1>",
             "<p>Every cell is recomputed from the experiment folder's files: Algorithm-3 items from the annotated "
             "recordings, head probabilities from <code>eval/&lt;split&gt;_predictions.mcap</code>. Thresholds are tuned "
             "per head on validation (max F1); the fixed-0.5 figures follow. Mean &plusmn; std over seeds, 95% t interval.</p>"]
    for split, tables in doc["splits"].items():
        labels = tables["labels"]
        parts.append(f"<h2>{esc(SPLIT_NAMES[split])}</h2>")
        for mode, title in (("tuned", "thresholds tuned on validation"), ("fixed", "threshold 0.5")):
            parts.append(f"<h3>{title}</h3><table><tr><th>row</th><th>recall</th><th>precision</th><th>F1</th>"
                         f"<th>accuracy</th>{''.join(f'<th>F1 {esc(x)}</th>' for x in labels)}<th>test items</th></tr>")
            for row, r in tables["rows"].items():
                s = r["summary"][mode]
                parts.append(f"<tr><td>{esc(NAMES[row])}</td>" + "".join(f"<td>{_cell(s[k])}</td>" for k in
                             ("recall", "precision", "f1", "accuracy"))
                             + "".join(f"<td>{v:.3f}</td>" for v in s["per_label_f1"]) + f"<td>{r['n_test']}</td></tr>")
            parts.append("</table>")
        parts.append("<h3>paired comparisons on the same test items (difference = B &minus; A)</h3><table><tr><th>A</th>"
                     "<th>B</th><th>figure</th><th>n</th><th>A</th><th>B</th><th>B &minus; A [95%]</th><th>p (Holm)</th>"
                     "<th>verdict</th></tr>")
        for c in tables["comparisons"]:
            parts.append(f"<tr><td>{esc(c['a'])}</td><td>{esc(c['b'])}</td><td>{esc(c['figure'])}</td><td>{c['n']}</td>"
                         f"<td>{c['mean_a']:.3f}</td><td>{c['mean_b']:.3f}</td><td>{c['diff']:+.3f} [{c['low']:+.3f}, "
                         f"{c['high']:+.3f}]</td><td>{c['p_holm']:.3g}</td><td>{esc(c['verdict'])}</td></tr>")
        parts.append("</table><h3>linear probe on each frozen representation (logistic regression per affordance)</h3>"
                     "<table><tr><th>row</th><th>F1 tuned</th><th>accuracy tuned</th><th>F1 at 0.5</th></tr>")
        for row, p in tables["linear_probe"].items():
            parts.append(f"<tr><td>{esc(NAMES[row])}</td><td>{p['tuned']['f1']:.3f}</td><td>{p['tuned']['accuracy']:.3f}"
                         f"</td><td>{p['fixed']['f1']:.3f}</td></tr>")
        parts.append("</table>")
        if pictures and split in pictures:
            parts.append(f"<p><img alt='test episode' src='data:image/png;base64,{pictures[split]}'></p>")
    parts.append("<h2>segmentation of the video split's test episodes (from the recorded masks)</h2>"
                 "<p>Object FG-ARI scores object pixels only; on a frame with one visible object it is all or "
                 "nothing (one stray pixel scores 0), so it is also given over the frames with 2+ objects.</p>"
                 "<table><tr><th>masks</th>" + "".join(f"<th>{esc(SEG_NAMES[k])}</th>" for k in SEGMENTATION_KEYS)
                 + "</tr>")
    for family, label in (("solv", "SOLV spatial binder (self-supervised, no labels in its loss)"),
                          ("supervised", "mask-supervised slot model (upper bound)")):
        seg = doc["segmentation"][family]
        parts.append(f"<tr><td>{esc(label)}</td>" + "".join(_seg_cell(seg, k) for k in SEGMENTATION_KEYS) + "</tr>")
    parts.append("</table>")
    parts += iterations_html(doc.get("iterations") or {})
    stages = doc["stages"]
    parts.append("<h2>cost per stage</h2><table><tr><th>stage</th><th>minutes</th></tr>" + "".join(
        f"<tr><td>{esc(k)}</td><td>{v['seconds'] / 60:.1f}</td></tr>" for k, v in stages.items()) + "</table>")
    return "\n".join(parts) + "\n</body>\n"


def write_report(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Computes the tables, writes `report.html` and `results.json`; returns the results."""
    root = Path(root)
    doc = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(doc, figures(root, doc))})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    console = Console(stderr=True)
    for split, tables in doc["splits"].items():
        table = Table(title=f"affordances, {SPLIT_NAMES[split]} (tuned thresholds)")
        for col in ("row", "recall", "precision", "F1", "accuracy"):
            table.add_column(col)
        for row, r in tables["rows"].items():
            s = r["summary"]["tuned"]
            table.add_row(row, *(f"{s[k]['mean']:.3f} ± {s[k]['std']:.3f}" for k in ("recall", "precision", "f1", "accuracy")))
        console.print(table)
    ablation = doc.get("iterations") or {}
    if ablation:
        table = Table(title="slot-iterations ablation, video split (tuned macro F1)")
        table.add_column("iterations")
        for row in AffordancesLayout.ITERATION_ROWS:
            table.add_column(row)
        for n in sorted(ablation, key=int):
            table.add_row(n, *(f"{ablation[n]['rows'][r]['summary']['tuned']['f1']['mean']:.3f}"
                               for r in AffordancesLayout.ITERATION_ROWS))
        console.print(table)
