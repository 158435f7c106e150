"""Study B's report page (`analysis.studies.vae_objects` computes what it shows).

Above every table, its design in words (unit, random levels, what an interval is over) and
whether its episodes were used to choose anything (`analysis.studies.selection`); the
pre-registered hypotheses first, then the tables, the final-losses family beside its table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from analysis.formatting import esc
from analysis.studies import vae_objects_plots as plots
from analysis.studies.paired import resolved
from analysis.studies.selection import HELD_OUT, USED, selection_note
from analysis.studies.verdicts import family_note, hypotheses_html, marker


def _a(path: str, label: str | None = None) -> str:
    return f"<a href='{esc(path)}'>{esc(label or path)}</a>"


def fmt(x: Any, digits: int = 1) -> str:
    """A number as the page writes it (thousands separated; None as '-')."""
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
            f"<td>{fmt(fr['expert_success_rate'], 2)} / {fmt(fr['expert_mean_reward'])}</td>"
            f"<td>{_a(runs['push'] + '/')} {_a(c['frames_file'], 'frames file')}</td></tr>")
        for kind, m in c["models"].items():
            fin = m["final"]
            study = c["study_val_loss"] if kind == "mlp" else None
            study_px = c["study_val_loss_per_pixel"] if kind == "mlp" else None
            losses.append(
                f"<tr><td>{n}</td><td>{esc(m['name'])}</td><td>{m['latent_dim']}</td><td>{fmt(m['params'])}</td>"
                f"<td>{m['epochs']}</td><td>{fmt(m['train_frames'])} / {fmt(m['val_frames'])}</td>"
                f"<td>{fmt(fin.get('train/loss'))}</td><td><b>{fmt(fin.get('val/loss'))}</b></td>"
                f"<td>{fmt(fin.get('val/bce'))}</td><td>{fmt(fin.get('val/kl'))}</td>"
                f"<td>{fmt(fin.get('val/active_dims'), 0)}</td><td>{fmt(m['val_loss_per_pixel'], 4)}</td>"
                f"<td>{fmt(study)}</td><td>{fmt(study_px, 4)}</td>"
                f"<td>{_a(m['checkpoint'], 'checkpoint')} {_a(m['training_run'], 'training run')} "
                f"{_a(runs['push'] + '/', 'frames from')}</td></tr>")
            d = m["distance"]["val"]
            dist.append(
                f"<tr><td>{n}</td><td>{esc(m['name'])}</td><td>{d.get('episodes')}</td>"
                f"<td>{fmt(d.get('start_mean'), 2)}</td><td>{fmt(d.get('end_mean'), 2)}</td>"
                f"<td>{fmt(d.get('end_over_start'), 2)}</td><td>{fmt(d.get('decreased_fraction'), 2)}</td>"
                f"<td>{fmt(d.get('spearman_true'), 2)}</td>"
                f"<td>{fmt(d.get('true_start_mean'), 3)} → {fmt(d.get('true_end_mean'), 3)}</td>"
                f"<td>{'yes' if d.get('decreases') else 'no'}</td>"
                f"<td>{_a(runs['latents'] + '/')} {_a(runs['goal_latents'] + '/')}<br><code>{esc(view)}</code></td></tr>")
    pixels = "".join(
        f"<tr><td>{c['n_objects']}</td>" + "".join(f"<td>{fmt(c['visible_object_pixels'][k])}</td>"
                                                   for k in ("goal", "first", "last"))
        + f"<td>{_a(c['runs']['push'] + '/')} {_a(c['runs']['goal'] + '/')}</td></tr>" for c in doc["counts"])
    return (
        "<h2>Frames per object count</h2><p class='note'>Counts of the frames files and runs (no statistics).</p>"
        f"<table>{head(['objects', 'episodes train / val', 'steps per episode', 'every', 'frames available train / val', 'frames used train / val', 'expert success / mean final reward', 'runs'])}{''.join(frames)}</table>"
        "<h2>Final losses (training runs)</h2><p class='note'>The last epoch's figures of each model's training "
        "run (validation: the mean over every validation frame). One VAE per object count and kind: no interval "
        "here; the intervals over validation episodes and the comparisons are in the next two tables.</p>"
        f"<table>{head(['objects', 'model', 'latent', 'parameters', 'epochs', 'frames train / val', 'train loss', 'val loss', 'val BCE', 'val KL', 'active dims', 'val loss / pixel', 'study val loss', 'study / pixel', 'files'])}{''.join(losses)}</table>"
        f"<h2>Latent distance to the goal along the push episodes ({esc(_val_label(doc))})</h2>"
        "<p class='note'><b>Design</b>: unit: a validation episode (its first and last step); means over "
        "episodes, one VAE per count and kind (its seed-to-seed spread is not measured); descriptive, no "
        "interval or test.</p>"
        f"<table>{head(['objects', 'model', 'episodes', 'start', 'end', 'end / start', 'share of episodes decreasing', 'Spearman with true distance', 'true distance start → end (m)', 'decreases', 'runs'])}{''.join(dist)}</table>"
        "<h3>Visible object pixels (mean over episodes)</h3><p class='note'>Every push episode; descriptive.</p>"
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
                             f"{fmt(d['start_mean'], 2)} → {fmt(d['end_mean'], 2)} (lower at the end in "
                             f"{round(d['decreased_fraction'] * d['episodes'])}/{d['episodes']} episodes; "
                             f"Spearman ρ with the true distance {fmt(d['spearman_true'], 2)})")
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
    order = ("record", "goals", "frames", "train", "annotate", "evaluate", "report")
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
        f"Every object count trains and validates on the <b>same number of frames</b> (validation: whole "
        f"episodes, never trained on); the study did not control this, so its comparison across counts mixes dataset size with difficulty.</p>"
        f"{hypotheses_html(doc.get('hypotheses'))}{_tables(root, doc)}{validation_html(doc)}"
        f"<p class='note'>Study B's final validation losses were 9,765.5 / 3,366.6 / 5,625.6 for 1 / 2 / 3 objects "
        f"on 240×320 masks; ours use {res}×{res} masks, so absolute values differ (a sum over "
        f"{res * res:,} instead of 76,800 pixels, and smaller objects). The per-pixel columns put both on one "
        f"scale, which still depends on how much of the image the objects cover. Goal frames are one-step "
        f"episodes of the goal arrangement (objects at goal_xy, yaw 0) with the arm swung out of view, so they "
        f"show every object; in push frames the arm hides objects it is above (the last frame has the hand "
        f"over the last-pushed object), which keeps the distance at the end above zero — see the visible "
        f"pixel table.</p>"
        f"<h2>Training and validation loss</h2>{img(plots.loss_plot(doc), 'loss per epoch')}"
        f"<h2>Latent distance to the goal over time</h2><p class='note'>{esc(_val_label(doc))}: {esc(verdict(doc))}</p>"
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


def _n(x: Any, f: str = ".3f") -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, f)


def _val_label(doc: dict[str, Any]) -> str:
    """"validation episodes" with what the registration says of them."""
    status = {s["selection"]["status"] for s in doc["counts"] if s.get("selection")}
    if USED in status:
        return "validation episodes, used for selection"
    return "validation episodes, held out" if status == {HELD_OUT} else "validation episodes (selection not recorded)"


def _interval(e: dict[str, Any] | None, digits: int) -> str:
    if not e:
        return "<td>–</td>"
    low = e["low"] if e["low"] is None else max(0.0, e["low"])  # a loss is >= 0: the interval is shown within it
    return (f"<td>{fmt(e['estimate'], digits)} <small>[{fmt(low, digits)}, {fmt(e['high'], digits)}]</small></td>")


def validation_html(doc: dict[str, Any]) -> str:
    """The evaluate stage's losses with intervals over validation episodes, and the family
    comparing object counts."""
    if not doc.get("design"):
        return ("<h2>Validation losses per frame</h2><p class='note'>This folder has no per-frame validation "
                "losses (it predates the evaluate stage): no interval or comparison.</p>")
    rows = []
    for c in doc["counts"]:
        for m in c["models"].values():
            v = m.get("validation") or {}
            rows.append(f"<tr><td>{c['n_objects']}</td><td>{esc(m['name'])}</td>"
                        f"{_interval(v.get('val_loss'), 1)}{_interval(v.get('val_loss_per_object_pixel'), 3)}"
                        f"<td>{fmt(c['val_object_pixels'])}</td><td>{_a(c['losses_file'] or '', 'per-frame losses')}</td></tr>")
    sel = next((c["selection"] for c in doc["counts"] if c.get("selection")), None)
    head = ("<tr><th>objects</th><th>model</th><th>val loss per frame [95%]</th><th>val loss per visible object "
            "pixel [95%]</th><th>object pixels per frame</th><th>file</th></tr>")
    return (f"<h2>Validation losses per frame (evaluate stage)</h2><p class='note'><b>Design</b>: "
            f"{esc(doc['design']['text'])}.</p>{selection_note(sel, 'the validation episodes')}"
            "<p class='note'>Loss per frame: BCE summed over pixels + KL, the model in eval mode (the training "
            "run's validation figure, here per frame). Per visible object pixel: per episode, its frames' total "
            "loss over their total object pixels (the true mask at the model's resolution), then the mean over "
            "episodes: raw loss grows with the area the objects cover, so the claim is registered on this one. "
            "Intervals: cluster-robust t over validation episodes, shown within [0, ∞) (a loss is not negative).</p>"
            f"<table>{head}{''.join(rows)}</table>{_comparisons(doc)}")


def _comparisons(doc: dict[str, Any]) -> str:
    rows = doc.get("comparisons") or []
    fam = (doc.get("families") or {}).get("final_losses")
    if not rows:
        return "<p class='note'>No comparison across object counts (one count, or no per-frame losses).</p>"
    head = ("<tr><th>comparison</th><th>figure</th><th>episodes</th><th>fewer objects</th><th>more objects</th>"
            "<th>difference</th><th>95% interval</th><th>adjusted interval</th><th>p</th><th>p (adjusted)</th>"
            "<th>verdict</th></tr>")
    body = "".join(
        f"<tr><td>{esc(c['b'])} − {esc(c['a'])}</td><td>{esc(c['figure'])}</td><td>{c['n_clusters']}</td>"
        f"<td>{_n(c['mean_second'])}</td><td>{_n(c['mean_first'])}</td><td>{_n(c['estimate'], '+.3f')}</td>"
        f"<td>[{_n(c['low'], '+.3f')}, {_n(c['high'], '+.3f')}]</td>"
        f"<td>[{_n(c['low_adjusted'], '+.3f')}, {_n(c['high_adjusted'], '+.3f')}]</td><td>{_n(c['p'], '.3g')}</td>"
        f"<td>{_n(c['p_adjusted'], '.3g')}</td><td>{esc(_verdict(c, doc))}</td></tr>" for c in rows)
    return (f"<h3>object counts compared (difference = more − fewer objects)</h3><p class='note'>Test: "
            f"{esc(rows[0]['test'])}. Raw loss is shown beside the per-pixel figure as exploratory. "
            f"{family_note(fam) if fam else ''}</p><table>{head}{body}</table>")


def _verdict(c: dict[str, Any], doc: dict[str, Any]) -> str:
    h = marker(doc.get("hypotheses"), c["a"], c["b"], c["figure"])
    return "exploratory" + (", resolved" if resolved(c) else "") + (f" · {h}" if h else "")
