"""The affordance study's report page (`analysis.studies.affordances` computes what it shows).

Above every table, its design in words (unit, random levels, what the ± and the interval
are over) and, for a table on episodes the folder's registration lists as used to choose
anything, that they were: such figures are never called held out.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from analysis.formatting import esc
from analysis.studies.affordance_stats import METRICS
from analysis.studies.affordances import BASELINE, SEGMENTATION_KEYS
from analysis.studies.manifest import AffordancesLayout, read_layout
from analysis.studies.paired import resolved
from analysis.studies.selection import selection_note
from analysis.studies.verdicts import family_note, hypotheses_html, marker
from analysis.training_runs import read_prediction_run

NAMES = {"temporal": "temporal (SOLV binder, the thesis's \u201cGT\u201d)", "oace": "OAcE_SOLV",
         "spatial": "spatial (SOLV, self-supervised)", "supervised": "mask-supervised slots (upper bound)",
         "random_cnn": "random CNN pooled per mask (floor)"}
SPLIT_NAMES = {"video": "video-based split (by episode)", "object": "object-based split (set A kinds train, unseen set B test)"}
SEG_NAMES = {"object_fg_ari": "object FG-ARI", "multi_object_fg_ari": "object FG-ARI, frames with 2+ objects",
             "miou": "mIoU", "mbo": "mBO", "video_object_fg_ari": "video object FG-ARI (clips of 5)"}
_CSS = ("body{font-family:sans-serif;margin:2em;max-width:80em} table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:.3em .6em;text-align:right} th{background:#eee}"
        "td:first-child{text-align:left} .note{color:#444;max-width:70em}")


def _n(x: Any, fmt: str = "+.3f") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _span(low: Any, high: Any) -> str:
    """A difference's interval, clipped to the range a difference of two shares lies in."""
    clip = lambda x: x if x is None or not math.isfinite(x) else min(1.0, max(-1.0, x))  # noqa: E731
    return f"[{_n(clip(low))}, {_n(clip(high))}]"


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
        seeds = doc["splits"][split]["rows"].get("temporal", {}).get("seeds")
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


def _design_note(design: dict[str, Any]) -> str:
    return f"<p class='note'><b>Design</b>: {esc(design['text'])}.</p>"


def _cell(s: dict[str, Any]) -> str:
    return (f"{s['mean']:.3f} &plusmn; {s['std']:.3f} <small>[{_n(s['low'], '.3f')}, {_n(s['high'], '.3f')}]"
            "</small>")


def _rows_table(tables: dict[str, Any], mode: str) -> str:
    labels = tables["labels"]
    parts = [f"<table><tr><th>row</th><th>recall</th><th>precision</th><th>F1</th><th>accuracy</th>"
             f"{''.join(f'<th>F1 {esc(x)}</th>' for x in labels)}<th>test items</th><th>heads</th></tr>"]
    for row, r in tables["rows"].items():
        s = r["summary"][mode]
        parts.append(f"<tr><td>{esc(NAMES.get(row, row))}</td>" + "".join(f"<td>{_cell(s[k])}</td>" for k in METRICS)
                     + "".join(f"<td>{v:.3f}</td>" for v in s["per_label_f1"])
                     + f"<td>{r['n_test']}</td><td>{len(r['seeds'])}</td></tr>")
    return "".join(parts) + "</table>"


def _verdict(c: dict[str, Any], doc: dict[str, Any]) -> str:
    h = marker(doc.get("hypotheses"), c["a"], c["b"], c["figure"])
    return "exploratory" + (", resolved" if resolved(c) else "") + (f" · {h}" if h else "")


def _comparisons(rows: list[dict[str, Any]], doc: dict[str, Any]) -> str:
    fam = (doc.get("families") or {}).get("table23")
    if not rows:
        return "<p class='note'>No comparison (the spatial row did not run).</p>"
    head = ("<tr><th>row − spatial</th><th>figure</th><th>episodes</th><th>spatial</th><th>row</th><th>difference</th>"
            "<th>95% interval</th><th>adjusted interval</th><th>p</th><th>p (adjusted)</th><th>bootstrap 95%</th>"
            "<th>swap p</th><th>verdict</th></tr>")
    body = "".join(
        f"<tr><td>{esc(c['b'])} − {esc(c['a'])}</td><td>{esc(c['figure'])}</td><td>{c['n_clusters']}</td>"
        f"<td>{_n(c['mean_second'], '.3f')}</td><td>{_n(c['mean_first'], '.3f')}</td><td>{_n(c['estimate'])}</td>"
        f"<td>{_span(c['low'], c['high'])}</td><td>{_span(c['low_adjusted'], c['high_adjusted'])}</td>"
        f"<td>{_n(c['p'], '.3g')}</td><td>{_n(c['p_adjusted'], '.3g')}</td>"
        f"<td>{_span(*c['bootstrap'])}</td><td>{_n(c['p_permutation'], '.3g')}</td>"
        f"<td>{esc(_verdict(c, doc))}</td></tr>" for c in rows)
    return (f"<h3>every row against {esc(BASELINE)} on the same test episodes (difference = row − spatial)</h3>"
            f"<p class='note'>Test: {esc(rows[0]['test'])}; intervals shown within [−1, 1], the range of a "
            f"difference of two shares. {family_note(fam) if fam else ''}</p><table>" + head + body + "</table>")


def _split_html(split: str, tables: dict[str, Any], doc: dict[str, Any], pictures: dict[str, str] | None) -> str:
    design, sel = tables["design"], tables["selection"]
    what = f"the {design['episodes']} test episodes of this split"
    parts = [f"<h2>{esc(SPLIT_NAMES[split])}</h2>", _design_note(design), selection_note(sel, what),
             "<h3>thresholds tuned on validation (Table 23)</h3><p class='note'>Each head's thresholds are tuned on "
             "the validation episodes (max F1 per affordance): those episodes are used for selection and no figure "
             "here is on them. Cells: mean &plusmn; std over heads [95% interval over test episodes, heads fixed: "
             "cluster-robust t on the logit scale around the linearised SE].</p>", _rows_table(tables, "tuned"), _comparisons(tables.get("comparisons") or [], doc),
             "<h3>threshold 0.5</h3><p class='note'>The same heads and design at a fixed threshold (nothing chosen); "
             "descriptive, no tests.</p>", _rows_table(tables, "fixed"),
             "<h3>linear probe on each frozen representation (logistic regression per affordance)</h3>"
             "<p class='note'>One probe per row (no seeds), thresholds tuned on validation; unit: the test item, the "
             "F1 interval over test episodes; descriptive, no tests.</p><table><tr><th>row</th><th>F1 tuned "
             "[95%]</th><th>accuracy tuned</th><th>F1 at 0.5</th></tr>"]
    for row, p in tables["linear_probe"].items():
        parts.append(f"<tr><td>{esc(NAMES.get(row, row))}</td><td>{p['tuned']['f1']:.3f} <small>[{_n(p['f1_low'], '.3f')},"
                     f" {_n(p['f1_high'], '.3f')}]</small></td><td>{p['tuned']['accuracy']:.3f}</td>"
                     f"<td>{p['fixed']['f1']:.3f}</td></tr>")
    parts.append("</table>")
    if pictures and split in pictures:
        parts.append(f"<p><img alt='test episode' src='data:image/png;base64,{pictures[split]}'></p>")
    return "".join(parts)


def _seg_cell(seg: dict[str, Any], key: str) -> str:
    s = seg[key]
    interval = f" [{_n(s.get('low'), '.3f')}, {_n(s.get('high'), '.3f')}]" if "low" in s else ""
    return f"<td>{_n(s['mean'], '.3f')}<small>{interval} (n {s['n']})</small></td>"


def iterations_html(ablation: dict[str, Any]) -> list[str]:
    """The slot-iterations section: F1 and accuracy of SOLV's rows per binding-iteration
    count (tuned thresholds, mean +- std over heads), the spatial masks' segmentation, and
    the figure of `affordances_plots.iterations_figure`."""
    from analysis.studies.affordances_plots import iterations_figure

    if not ablation:
        return []
    counts = sorted(ablation, key=int)
    rows = AffordancesLayout.ITERATION_ROWS
    parts = ["<h2>slot-iterations ablation (the thesis's Figure 43): video split, the spatial binder run with "
             "1-5 binding iterations at inference, SOLV's rows retrained per count</h2><p class='note'><b>Design</b>: "
             "unit: the test item (F1, accuracy) or frame (segmentation) of the video split's test episodes; random "
             "levels: head seed (F1, accuracy: the ± is the std over heads, no interval) and test episode "
             "(segmentation: the 95% interval over episodes); one spatial binder (one encoder seed) run with each "
             "count: its seed-to-seed spread is not measured. Exploratory: no tests.</p>"
             "<table><tr><th>iterations</th>"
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


def _registration_html(doc: dict[str, Any]) -> str:
    sel = (doc.get("registration") or {}).get("selection") or []
    if not sel:
        return ("<h2>sets used for selection</h2><p class='note'>None recorded: this folder predates registration "
                "(its thresholds were still tuned on its validation episodes).</p>")
    items = "".join(f"<li>{esc(s['set'])}: chose {esc(s['chose'])} ({len(s['items'])} episode files; recorded "
                    f"{esc(s['at'])})</li>" for s in sel)
    return ("<h2>sets used for selection</h2><p class='note'>The folder's registration: every set used to choose "
            f"anything. A figure on any of their episodes is labelled “used for selection”.</p><ul>{items}</ul>")


def render_html(doc: dict[str, Any], pictures: dict[str, str] | None = None) -> str:
    """The self-contained report page."""
    parts = ["<!doctype html><meta charset='utf-8'><title>affordances</title>", f"<style>{_CSS}</style><body>",
             "<h1>Affordance categorization (study A, Table 23's form) on rolldeck's action videos</h1>",
             "<p class='note'>Every cell is recomputed from the experiment folder's files: Algorithm-3 items from the "
             "annotated recordings, head probabilities from <code>eval/&lt;split&gt;_predictions.mcap</code>. The unit "
             "of analysis is the item; the items of one test episode are one cluster (never independent): every "
             "interval and test works on whole test episodes (cluster-robust t over episodes; the cluster bootstrap "
             "and the swap test beside). Head seeds are the other random level (the ± over heads). One encoder seed "
             "per row: the encoder's seed-to-seed spread is not measured.</p>",
             hypotheses_html(doc.get("hypotheses"))]
    for split, tables in doc["splits"].items():
        parts.append(_split_html(split, tables, doc, pictures))
    seg_design = ("unit: a frame (every k-th step; video FG-ARI: a clip of 5) of the video split's test episodes; "
                  "random levels: test episode (the 95% cluster-robust t interval is over episodes, on the logit "
                  "scale within the figure's range); one encoder seed: its seed-to-seed spread is not measured")
    parts.append("<h2>segmentation of the video split's test episodes (from the recorded masks)</h2>"
                 f"<p class='note'><b>Design</b>: {esc(seg_design)}.</p>"
                 + selection_note(doc.get("segmentation_selection"), "the video split's test episodes")
                 + "<p class='note'>Object FG-ARI scores object pixels only; on a frame with one visible object it is "
                 "all or nothing (one stray pixel scores 0), so it is also given over the frames with 2+ objects. "
                 "Descriptive, no tests.</p><table><tr><th>masks</th>"
                 + "".join(f"<th>{esc(SEG_NAMES[k])}</th>" for k in SEGMENTATION_KEYS) + "</tr>")
    for family, label in (("solv", "SOLV spatial binder (self-supervised, no labels in its loss)"),
                          ("supervised", "mask-supervised slot model (upper bound)")):
        seg = doc["segmentation"][family]
        parts.append(f"<tr><td>{esc(label)}</td>" + "".join(_seg_cell(seg, k) for k in SEGMENTATION_KEYS) + "</tr>")
    parts.append("</table>")
    parts += iterations_html(doc.get("iterations") or {})
    parts.append(_registration_html(doc))
    stages = doc["stages"]
    parts.append("<h2>cost per stage</h2><table><tr><th>stage</th><th>minutes</th></tr>" + "".join(
        f"<tr><td>{esc(k)}</td><td>{v['seconds'] / 60:.1f}</td></tr>" for k, v in stages.items()) + "</table>")
    return "\n".join(parts) + "\n</body>\n"
