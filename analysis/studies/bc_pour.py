"""Study A's policy table from an experiment folder (`rolldeck experiment bc-pour`).

Every number comes from replaying the evaluation runs the folder's manifest
(`experiment.json`, its `BCPourLayout`) lists (episode summaries: success = at least one
sphere in the target cup, reward = % of the 12 spheres in it) and from the agents' training-run files. The table has the study's
form: per encoder its representation size, success rate and mean reward as mean +- std
over the agents (seeds), a Wilson 95% interval of the pooled success rate and a t 95%
interval of the mean reward over agents. Each cell links to the runs behind it. Beside it,
the merged-mask figures of the demos (`analysis.studies.bc_pour_merge`), and every row
compared with the reference row (`slots`) on the same scenes: pairs are (agent seed, scene
seed), exact McNemar on success and a paired t interval on reward
(`analysis.studies.paired`). With the SOLV rows, the fine-tuning comparison (study A's
OcE_SOLV_SS against OcE_SOLV_YT) pairs them as FINE_TUNING lists.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from analysis.errors import AnalysisError
from analysis.formatting import esc, json_safe
from analysis.links import DEFAULT_VIEWER, episode_link
from analysis.metrics.stats import policy_summary, seed_table, t_interval
from analysis.output_files import replace_files
from analysis.replay import open_episode, open_run
from analysis.studies import bc_pour_plots
from analysis.studies.bc_pour_merge import (
    merge_figures,
    merge_table_html,
    row_merge_table_html,
    row_merges,
)
from analysis.studies.manifest import BC_POUR, BCPourLayout, read_layout
from analysis.studies.paired import compare_rows, resolved
from analysis.training_runs import read_training_run


def run_episodes(run_dir: Path) -> list[dict[str, Any]]:
    """Outcome of every finished episode of a run, replayed from its files."""
    out = []
    for path in open_run(run_dir).episode_paths:
        with open_episode(path) as ep:
            if ep.summary is None:
                continue
            out.append({"file": path.name, "index": ep.info.episode_index, "seed": ep.info.seed,
                        "success": bool(ep.summary.success), "reward": float(ep.summary.reward),
                        "spheres": float(ep.summary.extra.get("spheres_in_target", float("nan"))),
                        "length": int(ep.summary.length), "policy": ep.info.policy})
    return out


REFERENCE = "slots"
"""The row every other row is compared with (study A's design: 4 merged slots, what+where)."""


FINE_TUNING: tuple[tuple[str, str], ...] = (
    ("solv_pretrained", "solv_finetuned"),  # does fine-tuning on action videos help? (0.46 -> 0.61 in study A)
    ("solv_finetuned", "solv_oace"),
    ("solv_act", "solv_finetuned"),  # does pretraining without interaction add to action videos alone?
    ("solv_act", "solv_oace"),  # OAcE's slots against the spatial slots it maps
    ("solv_finetuned", "solv_oace_finetuned"),  # the same, on the fine-tuned binder
    ("solv_oace", "solv_oace_finetuned"),
)
"""(a, b) row pairs of the fine-tuning comparison (difference = b - a), where both ran."""
MERGE_PAIRS: tuple[tuple[str, str], ...] = (
    ("slots", "slots_occupied"),
    ("solv_finetuned", "solv_finetuned_occupied"),
    ("solv_oace_finetuned", "solv_oace_finetuned_occupied"),
)
"""(a, b) row pairs of the merge comparison: the same agents' recorded sets, merged by cosine
on the slot vectors (a) or by the "occupied" merge (b)."""


def comparisons(encoders: list[dict[str, Any]], reference: str = REFERENCE,
                pairs: tuple[tuple[str, str], ...] | None = None) -> list[dict[str, Any]]:
    """Each row against `reference` (difference = row - reference), paired on the same scenes;
    or, given `pairs`, each (a, b) of them that both ran (difference = b - a)."""
    rows = {e["name"]: {s["seed"]: s["episodes"] for s in e["seeds"]} for e in encoders}
    if pairs is None:
        pairs = tuple((reference, name) for name in rows if name != reference) if reference in rows else ()
    out = []
    for a, b in pairs:
        if a in rows and b in rows:
            out += [{"a": a, "b": b, **c} for c in compare_rows(rows[a], rows[b], value="reward", better=1)]
    return out


def _curve(agent: Path) -> list[dict[str, Any]]:
    run = agent.with_name(agent.stem + ".train.mcap")
    return read_training_run(run)[1] if run.is_file() else []


def _final(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [r.get(key) for r in rows if isinstance(r.get(key), int | float)]
    return float(vals[-1]) if vals else None


def _rows(root: Path, layout: BCPourLayout, split: str | None) -> list[dict[str, Any]]:
    """The table's rows on one evaluation split (None: the training distribution)."""
    encoders = []
    for name in layout.order:
        entry = layout.encoders[name]
        runs = entry.runs if split is None else entry.split_runs.get(split, {})
        per_seed = []
        for seed, rel in sorted(runs.items()):
            episodes = run_episodes(root / rel)
            if not episodes:
                continue
            summary = policy_summary([e["success"] for e in episodes], [e["reward"] for e in episodes])
            curve = _curve(root / entry.agents[seed])
            per_seed.append({"seed": seed, "run": rel, "agent": entry.agents[seed],
                             "val_loss": _final(curve, "val/loss"), "val_joint_rmse": _final(curve, "val/joint_rmse"),
                             "curve": curve,
                             "summary": summary, "episodes": episodes})
        if not per_seed:
            continue
        table = seed_table([s["summary"] for s in per_seed])
        table["reward_ci95"] = list(t_interval([s["summary"]["mean_reward"] for s in per_seed]))
        table["episodes"] = sum(s["summary"]["episodes"] for s in per_seed)
        encoders.append({"name": name, "size": entry.size, "ablation": entry.ablation, "merge": entry.merge,
                         "table": table, "seeds": per_seed})
    return encoders


def compute(root: Path) -> dict[str, Any]:
    """The results document (what results.json holds)."""
    manifest, layout = read_layout(root, BCPourLayout)
    demos = run_episodes(root / layout.demos)
    encoders = _rows(root, layout, None)
    if not encoders:
        raise AnalysisError(f"{root}: no evaluated episodes yet")
    splits = {}
    for split in layout.splits:
        rows = _rows(root, layout, split)
        if rows:
            splits[split] = {"encoders": rows, "comparisons": comparisons(rows)}
    demo_summary = policy_summary([e["success"] for e in demos], [e["reward"] for e in demos]) if demos else None
    return {"experiment": BC_POUR, "config": manifest.config, "stages": manifest.stages_json(),
            "code_version": manifest.code_version, "demos": {"run": layout.demos, "summary": demo_summary},
            "merge": merge_figures(root / layout.demos, root=root), "row_merge": row_merges(root, encoders), "encoders": encoders,
            "comparisons": comparisons(encoders), "fine_tuning": comparisons(encoders, pairs=FINE_TUNING),
            "merge_pairs": comparisons(encoders, pairs=MERGE_PAIRS), "splits": splits}


def _pm(mean: float, std: float, digits: int) -> str:
    if std != std:  # one agent: no spread
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _ci(pair: list[float]) -> str:
    lo, hi = pair
    if lo != lo or hi != hi:
        return "-"
    lo = 0.0 if abs(lo) < 1e-9 else lo  # Wilson's lower bound at 0 successes is 0 up to rounding
    return f"[{lo:.3g}, {hi:.3g}]"


def _cell(text: str, anchor: str) -> str:
    return f'<td><a href="#{anchor}">{esc(text)}</a></td>'


def _table_html(encoders: list[dict[str, Any]], prefix: str = "") -> str:
    head = ("<tr><th>encoder</th><th>size</th><th>agents</th><th>episodes</th><th>success (mean ± std)</th>"
            "<th>success Wilson 95% (pooled)</th><th>mean reward (mean ± std)</th><th>reward t 95%</th>"
            "<th>BC val loss</th></tr>")
    rows = []
    for e in encoders:
        t, a = e["table"], f"{prefix}runs-{e['name']}"
        vals = [s["val_loss"] for s in e["seeds"] if s["val_loss"] is not None]
        rows.append("<tr>" + "".join([
            _cell(e["name"] + (" (ablation)" if e["ablation"] else ""), a), _cell(str(e["size"]), a),
            _cell(str(t["seeds"]), a), _cell(str(t["episodes"]), a),
            _cell(_pm(t["success_mean"], t["success_std"], 2), a), _cell(_ci(t["success_ci95"]), a),
            _cell(_pm(t["reward_mean"], t["reward_std"], 2), a), _cell(_ci(t["reward_ci95"]), a),
            _cell(f"{sum(vals) / len(vals):.3f}" if vals else "-", a)]) + "</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _pairs_html(rows: list[dict[str, Any]], title: str, note: str) -> str:
    """A pair table (`comparisons(..., pairs=...)`) under `title`; '' when no pair ran."""
    return _comparison_html(rows, "h2", title=title, note=f"<p class='note'>{note} Same tests as above, b − a.</p>") \
        if rows else ""


FINE_TUNING_NOTE = (
    "Study A's headline: its SOLV encoder fine-tuned on action videos (OcE_SOLV_SS, "
    "0.61 ± 0.04) against the same encoder pretrained on general videos only (OcE_SOLV_YT, 0.46 ± 0.06). "
    "Here: <code>solv_pretrained</code>, the self-supervised binder trained on <code>act</code> episodes of "
    "split <code>observe</code> (no object interaction); <code>solv_finetuned</code>, it trained further "
    "on the action videos; <code>solv_act</code>, the binder trained on the action videos only; "
    "<code>solv_oace</code>, the OAcE MLP's slots of <code>solv_act</code>'s (<code>solv_oace_finetuned</code>: "
    "an OAcE trained the same way on <code>solv_finetuned</code>'s). None of them saw a pour frame.")
MERGE_NOTE = (
    "Each pair: the same encoder's recorded slot sets, merged to 4 for the policy by cosine "
    "distance on the slot vectors (a: the merge the thesis's slot merger does) or by the \"occupied\" merge "
    "(b: slots holding under 1% of the mask mass set aside, cosine mixed with mask overlap; "
    "<code>analysis.slot_merge_options</code>). Each row trains its own agents on the same demos.")


def _comparison_html(rows: list[dict[str, Any]], heading: str = "h2", *, title: str = "Paired comparisons",
                     note: str | None = None) -> str:
    if not rows:
        return "<p class='note'>No paired comparison (the reference row did not run).</p>"
    if note is None:
        note = (f"<p class='note'>Every row against <code>{esc(rows[0]['a'])}</code> on the "
                "same scenes: pairs are (agent seed, scene seed); exact McNemar on success, paired t on reward, Holm "
                "within each row. Resolved: the 95% interval of the difference excludes 0 and the test is significant after Holm.</p>")
    head = ("<tr><th>row − reference</th><th>figure</th><th>pairs</th><th>reference</th><th>row</th>"
            "<th>difference</th><th>95% interval</th><th>p (Holm)</th><th>test</th><th>verdict</th></tr>")
    body = "".join(
        f"<tr><td>{esc(c['b'])} − {esc(c['a'])}</td><td>{esc(c['figure'])}</td><td>{c['n']}</td>"
        f"<td>{c['mean_a']:.3f}</td><td>{c['mean_b']:.3f}</td><td>{c['diff']:+.3f}</td>"
        f"<td>[{c['low']:+.3f}, {c['high']:+.3f}]</td><td>{c['p_holm']:.3g}</td><td>{esc(c['test'])}</td>"
        f"<td>{esc(c['verdict'])}{' (resolved)' if resolved(c) else ''}</td></tr>" for c in rows)
    return f"<{heading}>{esc(title)}</{heading}>{note}<table>{head}{body}</table>"


SPLIT_NOTES = {"ood-colour": "target and distractors in hues held out of training",
               "ood-kind": "a bowl (a distractor kind held out of training) in every scene",
               "ood": "held-out hues and the held-out kind together"}


def _splits_html(splits: dict[str, Any]) -> str:
    parts = []
    for split, doc in splits.items():
        main = [e for e in doc["encoders"] if not e["ablation"]]
        bars = bc_pour_plots.outcome_bars(main, split)
        comparison = _comparison_html(doc["comparisons"], "h3")
        parts.append(f"<h2>Held-out split: {esc(split)}</h2><p class='note'>The same agents (trained on the train "
                     f"split's demos) on {esc(split)} scenes: {esc(SPLIT_NOTES.get(split, ''))}.</p>"
                     f"{_table_html(doc['encoders'], f'{split}-')}{comparison}"
                     + (f'<img class="plot" src="data:image/png;base64,{bars}">' if bars else ""))
    return "".join(parts)


def _view(root: Path, run: str, ep: dict[str, Any]) -> str:
    return f"rolldeck view {root / run} --episode {ep['index']}"


def _episode_links(root: Path, run: str, episodes: list[dict[str, Any]], viewer: str) -> str:
    links = []
    for ep in sorted(episodes, key=lambda e: e["index"]):
        cls = "ok" if ep["success"] else "ko"
        links.append(f"<a class='{cls}' href='{esc(episode_link(root / run, ep['index'], viewer=viewer))}' "
                     f"title='seed {ep['seed']}: reward {ep['reward']:.0f}'>{ep['index']}</a>")
    return " ".join(links)


def _runs_html(root: Path, encoders: list[dict[str, Any]], viewer: str, prefix: str = "") -> str:
    parts = [f"<h2>Runs behind each row{' (' + prefix[:-1] + ')' if prefix else ''}</h2><p class='note'>Each agent's evaluation run. Start the viewer "
             f"with <code>rolldeck view {esc(str(root / 'eval'))}</code> (at {esc(viewer)}); then a click on an episode "
             "number (green: success, red: failure; hover for its reward) opens that episode in it. Folder "
             "links open the run's files; the commands open an episode from a terminal.</p>"]
    for e in encoders:
        parts.append(f"<h3 id='{esc(prefix)}runs-{esc(e['name'])}'>{esc(e['name'])}</h3><table><tr><th>agent</th><th>run</th>"
                     "<th>success</th><th>mean reward</th><th>episodes (open in the viewer)</th>"
                     "<th>best and worst episode</th></tr>")
        for s in e["seeds"]:
            eps = sorted(s["episodes"], key=lambda x: (x["reward"], x["success"]))
            worst, best = eps[0], eps[-1]
            sm = s["summary"]
            parts.append(
                f"<tr><td>seed {s['seed']} (<a href='{esc(s['agent'])}'>policy</a>)</td>"
                f"<td><a href='{esc(s['run'])}/'>{esc(s['run'])}</a></td>"
                f"<td>{sm['success_rate']:.2f}</td><td>{sm['mean_reward']:.2f}</td>"
                f"<td class='eps'>{_episode_links(root, s['run'], s['episodes'], viewer)}</td>"
                f"<td><code>{esc(_view(root, s['run'], best))}</code> ({best['reward']:.0f})<br>"
                f"<code>{esc(_view(root, s['run'], worst))}</code> ({worst['reward']:.0f})</td></tr>")
        parts.append("</table>")
    return "".join(parts)


def render_html(root: Path, doc: dict[str, Any], *, viewer: str = DEFAULT_VIEWER) -> str:
    """The self-contained report page."""
    encoders, splits = doc["encoders"], doc.get("splits") or {}
    main = [e for e in encoders if not e["ablation"]]
    demo = doc["demos"]["summary"]
    stages = doc.get("stages", {})
    timing = ", ".join(f"{k} {v['seconds'] / 60:.1f} min" for k, v in stages.items())
    cfg = doc.get("config") or {}
    figs = [bc_pour_plots.outcome_bars(main, "main table"), bc_pour_plots.ablation_plots(encoders),
            bc_pour_plots.reward_histograms(encoders), bc_pour_plots.per_scene(encoders), bc_pour_plots.bc_curves(encoders)]
    figs += [base64.b64encode(p.read_bytes()).decode("ascii") for p in sorted((root / "figures").glob("*.png"))]
    imgs = "".join(f'<img class="plot" src="data:image/png;base64,{f}">' for f in figs if f)
    css = ("body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}"
           "table{border-collapse:collapse;margin:8px 0 18px;font-size:13px}th,td{border:1px solid #ccc;"
           "padding:3px 8px;text-align:right}th{background:#f0f0f0}td:first-child{text-align:left}"
           "code{background:#f4f4f4;font-size:11px}img.plot{max-width:100%;display:block;margin:8px 0}"
           ".note{color:#555;font-size:13px}td.eps{text-align:left;max-width:520px;font-size:11px}"
           "a.ok{color:#080}a.ko{color:#b00}")
    demo_line = (f"{demo['episodes']} expert demos, success {demo['success_rate']:.2f}, mean reward "
                 f"{demo['mean_reward']:.1f}" if demo else "no demos")
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>bc-pour: {esc(root.name)}</title>"
        f"<style>{css}</style></head><body><h1>Study A: BC on {esc(str(cfg.get('task') or 'pour'))}, encoder table</h1>"
        f"<p class='note'>{esc(str(root))}: {esc(cfg.get('preset', ''))} preset, {esc(demo_line)}; "
        f"{cfg.get('agents')} agents per encoder × {cfg.get('eval_episodes')} evaluation rollouts "
        f"(the same scenes for every agent). Success = at least one sphere in the target cup; reward = % "
        f"of the 12 spheres in it. ± is the std over agents. {_frames_note(cfg)} Stage times: {esc(timing)}.</p>"
        f"<h2>Table</h2>{_table_html(encoders)}"
        "<p class='note'>Study A's own table (a different simulator and demos, for reference only): "
        "slots fine-tuned 0.61 ± 0.04 / 25.25 ± 2.95, slots not fine-tuned 0.46 ± 0.06 / 15.07 ± 2.24, "
        "DINOv2 0.55 ± 0.04 / 18.72 ± 1.78.</p>"
        f"{_comparison_html(doc.get('comparisons') or [])}{_pairs_html(doc.get('fine_tuning') or [], 'Fine-tuning comparison (SOLV rows)', FINE_TUNING_NOTE)}"
        f"{_pairs_html(doc.get('merge_pairs') or [], 'Merge comparison', MERGE_NOTE)}"
        f"{_splits_html(splits)}{merge_table_html(doc.get('merge'))}{row_merge_table_html(doc.get('row_merge'))}"
        f"<h2>Plots</h2>{imgs}{_runs_html(root, encoders, viewer)}"
        + "".join(_runs_html(root, d["encoders"], viewer, f"{s}-") for s, d in splits.items())
        + "</body></html>")


def _frames_note(cfg: dict[str, Any]) -> str:
    """What the evaluation recordings keep of the camera (the cost/viewing trade-off)."""
    k = int(cfg.get("eval_frame_every") or 1)
    if k == 1:
        return "Evaluation episodes keep every camera frame."
    return (f"Evaluation episodes keep the camera frame of every {k}th step and the last (the policy "
            f"looks every {cfg.get('replan', 10)} steps); other steps are neither rendered nor recorded, "
            "which cuts evaluation to about physics alone. Their state, rewards and actions are recorded every "
            "step; set eval_frame_every to 1 for every frame.")


def write_report(root: str | os.PathLike[str], *, viewer: str = DEFAULT_VIEWER) -> dict[str, Any]:
    """Writes `report.html` and `results.json` into the experiment folder; returns the results.
    Episode links open in the viewer at `viewer` (host:port)."""
    root = Path(root)
    doc = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(root, doc, viewer=viewer)})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    """The table on the terminal."""
    table = Table(title="bc-pour: success and mean reward over agents")
    for col in ("encoder", "size", "agents", "success", "Wilson 95%", "mean reward", "t 95%"):
        table.add_column(col, justify="left" if col == "encoder" else "right")
    for e in doc["encoders"]:
        t = e["table"]
        table.add_row(e["name"] + (" *" if e["ablation"] else ""), str(e["size"]), str(t["seeds"]),
                      _pm(t["success_mean"], t["success_std"], 2), _ci(t["success_ci95"]),
                      _pm(t["reward_mean"], t["reward_std"], 2), _ci(t["reward_ci95"]))
    Console().print(table)
    for split, rows in [("train", doc.get("comparisons") or []), ("fine-tuning", doc.get("fine_tuning") or []),
                        ("merge", doc.get("merge_pairs") or []),
                        *((s, d["comparisons"]) for s, d in (doc.get("splits") or {}).items())]:
        for c in rows:
            if resolved(c):
                Console().print(f"resolved ({split}): {c['b']} − {c['a']} {c['figure']} {c['diff']:+.3f} "
                                f"[{c['low']:+.3f}, {c['high']:+.3f}] ({c['verdict']})")
    for split, d in (doc.get("splits") or {}).items():
        sub = Table(title=f"bc-pour, held-out split {split}")
        for col in ("encoder", "success", "Wilson 95%", "mean reward"):
            sub.add_column(col, justify="left" if col == "encoder" else "right")
        for e in d["encoders"]:
            t = e["table"]
            sub.add_row(e["name"] + (" *" if e["ablation"] else ""), _pm(t["success_mean"], t["success_std"], 2),
                        _ci(t["success_ci95"]), _pm(t["reward_mean"], t["reward_std"], 2))
        Console().print(sub)
