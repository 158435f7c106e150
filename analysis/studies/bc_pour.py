"""Study A's policy table from an experiment folder (`rolldeck experiment bc-pour`).

Every number comes from replaying the evaluation runs the folder's manifest
(`experiment.json`, its `BCPourLayout`) lists (episode summaries: success = at least one
sphere in the target cup, reward = % of the 12 spheres in it) and from the agents' training-run files. The table has the study's
form: per encoder its representation size, success rate and mean reward as mean +- std
over the agents (seeds), and beside each the 95% interval of the mean over rollouts,
clustered at the agent seed (`analysis.studies.bc_pour_stats`: the design, stated at the
top of every table, is rollouts within agent seeds, one encoder seed per row). Each cell
links to the runs behind it. Beside it, the merged-mask figures of the demos
(`analysis.studies.bc_pour_merge`), and every row compared with the reference row (`slots`)
on the same scenes, paired on (agent seed, scene seed) and clustered at the agent seed; the
comparisons of the main table and its held-out splits are one family (Holm or BH, the
config's `correction`), and only that family's adjustment calls a row resolved. With the
SOLV rows, the fine-tuning comparison (study A's OcE_SOLV_SS against OcE_SOLV_YT) pairs them
as FINE_TUNING lists. The folder's pre-registered hypotheses get their verdicts
(`analysis.studies.verdicts`); every other figure is exploratory.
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
from analysis.metrics.stats import mean_std, policy_summary
from analysis.output_files import replace_files
from analysis.replay import open_episode, open_run
from analysis.studies import bc_pour_plots
from analysis.studies.bc_pour_merge import (
    merge_figures,
    merge_table_html,
    row_merge_table_html,
    row_merges,
)
from analysis.studies.bc_pour_stats import (
    FINE_TUNING,
    MERGE_PAIRS,
    PAIRING,
    REFERENCE,
    TRAIN,
    design,
    families,
    hypothesis_tests,
    row_estimates,
    rows_of,
)
from analysis.studies.manifest import BC_POUR, BCPourLayout, read_layout
from analysis.studies.paired import resolved
from analysis.studies.verdicts import (
    family_note,
    hypotheses_html,
    judge_study,
    marker,
    print_hypotheses,
)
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
            summary = {k: v for k, v in summary.items() if not k.endswith("_ci95")}  # per agent: not the design's
            curve = _curve(root / entry.agents[seed])
            per_seed.append({"seed": seed, "run": rel, "agent": entry.agents[seed],
                             "val_loss": _final(curve, "val/loss"), "val_joint_rmse": _final(curve, "val/joint_rmse"),
                             "curve": curve,
                             "summary": summary, "episodes": episodes})
        if not per_seed:
            continue
        success_mean, success_std = mean_std([s["summary"]["success_rate"] for s in per_seed])
        reward_mean, reward_std = mean_std([s["summary"]["mean_reward"] for s in per_seed])
        table: dict[str, Any] = {"seeds": len(per_seed), "success_mean": success_mean, "success_std": success_std,
                                 "reward_mean": reward_mean, "reward_std": reward_std,
                                 "episodes": sum(s["summary"]["episodes"] for s in per_seed)}
        estimates = row_estimates(rows_of([{"name": name, "seeds": per_seed}])[name])
        for metric, est in estimates.items():  # clustered at the agent seed, inside the metric's range
            table[f"{metric}_interval"] = [est["low"], est["high"]]
        encoders.append({"name": name, "size": entry.size, "ablation": entry.ablation, "merge": entry.merge,
                         "table": table, "estimates": estimates, "seeds": per_seed})
    return encoders


def compute(root: Path) -> dict[str, Any]:
    """The results document (what results.json holds)."""
    manifest, layout = read_layout(root, BCPourLayout)
    demos = run_episodes(root / layout.demos)
    encoders = _rows(root, layout, None)
    if not encoders:
        raise AnalysisError(f"{root}: no evaluated episodes yet")
    held = {split: rows for split in layout.splits if (rows := _rows(root, layout, split))}
    correction = str(manifest.config.get("correction", "holm"))
    tables = families(encoders, held, correction)
    splits = {split: {"encoders": rows, "design": design(rows), "comparisons": tables["split_comparisons"][split]}
              for split, rows in held.items()}
    hypotheses = judge_study(manifest, hypothesis_tests(encoders), correction=correction,
                             name=f"bc-pour pre-registered hypotheses ({TRAIN} split)")
    demo_summary = policy_summary([e["success"] for e in demos], [e["reward"] for e in demos]) if demos else None
    return {"experiment": BC_POUR, "config": manifest.config, "stages": manifest.stages_json(),
            "code_version": manifest.code_version, "demos": {"run": layout.demos, "summary": demo_summary},
            "merge": merge_figures(root / layout.demos, root=root), "row_merge": row_merges(root, encoders),
            "design": design(encoders), "encoders": encoders, "families": tables["families"],
            "hypotheses": hypotheses, "comparisons": tables["comparisons"], "fine_tuning": tables["fine_tuning"],
            "merge_pairs": tables["merge_pairs"], "splits": splits, "reference": REFERENCE,
            "pairs": {"fine_tuning": FINE_TUNING, "merge": MERGE_PAIRS}}


def _pm(mean: float, std: float, digits: int) -> str:
    if std != std:  # one agent: no spread
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _ci(pair: list[float | None], digits: int = 3) -> str:
    lo, hi = pair
    if lo is None or hi is None or lo != lo or hi != hi:
        return "-"
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _cell(text: str, anchor: str) -> str:
    return f'<td><a href="#{anchor}">{esc(text)}</a></td>'


def _design_note(design_doc: dict[str, Any] | None) -> str:
    """The design in words, at the top of a table."""
    return f"<p class='note'><b>Design</b>: {esc(design_doc['text'])}.</p>" if design_doc else ""


def _table_html(encoders: list[dict[str, Any]], prefix: str = "", design_doc: dict[str, Any] | None = None) -> str:
    head = ("<tr><th>encoder</th><th>size</th><th>agents</th><th>episodes</th><th>success (mean ± std)</th>"
            "<th>success 95% (clustered at agent seed)</th><th>mean reward (mean ± std)</th>"
            "<th>reward 95% (clustered at agent seed)</th><th>BC val loss</th></tr>")
    rows = []
    for e in encoders:
        t, a = e["table"], f"{prefix}runs-{e['name']}"
        vals = [s["val_loss"] for s in e["seeds"] if s["val_loss"] is not None]
        rows.append("<tr>" + "".join([
            _cell(e["name"] + (" (ablation)" if e["ablation"] else ""), a), _cell(str(e["size"]), a),
            _cell(str(t["seeds"]), a), _cell(str(t["episodes"]), a),
            _cell(_pm(t["success_mean"], t["success_std"], 2), a), _cell(_ci(t["success_interval"]), a),
            _cell(_pm(t["reward_mean"], t["reward_std"], 2), a), _cell(_ci(t["reward_interval"], 1), a),
            _cell(f"{sum(vals) / len(vals):.3f}" if vals else "-", a)]) + "</tr>")
    return (f"{_design_note(design_doc)}<p class='note'>± is the std over agents; each interval is the mean over "
            "rollouts with the cluster-robust t interval at the agent seed (agents − 1 df), built on the logit "
            "scale so it stays inside [0, 1] (success) and [0, 100] (reward).</p>"
            f"<table>{head}{''.join(rows)}</table>")


def _pairs_html(rows: list[dict[str, Any]], title: str, note: str, doc: dict[str, Any], family: str) -> str:
    """A pair table (rows of one family) under `title`; '' when no pair ran."""
    if not rows:
        return ""
    return _comparison_html(rows, doc, family, title=title, lead=f"{note} Same tests as above, b − a.")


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


def _n(x: float | None, fmt: str = "+.3f") -> str:
    return "–" if x is None or x != x else format(x, fmt)


def _verdict(c: dict[str, Any], doc: dict[str, Any]) -> str:
    """"exploratory[, resolved][ · H<i>]" of one comparison row."""
    h = marker(doc.get("hypotheses"), c["a"], c["b"], c["figure"]) if c["split"] == TRAIN else ""
    return "exploratory" + (", resolved" if resolved(c) else "") + (f" · {h}" if h else "")


def _comparison_html(rows: list[dict[str, Any]], doc: dict[str, Any], family: str, heading: str = "h2", *,
                     title: str = "Paired comparisons", lead: str | None = None) -> str:
    if not rows:
        return "<p class='note'>No paired comparison (the reference row did not run).</p>"
    fam = (doc.get("families") or {}).get(family)
    lead = lead or f"Every row against <code>{esc(rows[0]['a'])}</code> on the same scenes."
    design_doc = (doc.get("splits") or {}).get(rows[0]["split"], {}).get("design") or doc.get("design")
    note = (f"{_design_note(design_doc)}<p class='note'>{lead} {esc(PAIRING)} "
            f"{family_note(fam) if fam else ''}</p>")
    head = ("<tr><th>row − reference</th><th>figure</th><th>pairs</th><th>agents</th><th>reference</th><th>row</th>"
            "<th>difference</th><th>95% interval</th><th>adjusted interval</th><th>p</th><th>p (adjusted)</th>"
            "<th>sign-flip p</th><th>verdict</th></tr>")
    body = "".join(
        f"<tr><td>{esc(c['b'])} − {esc(c['a'])}</td><td>{esc(c['figure'])}</td><td>{c['n_units']}</td>"
        f"<td>{c['n_clusters']}</td><td>{_n(c['mean_second'], '.3f')}</td><td>{_n(c['mean_first'], '.3f')}</td>"
        f"<td>{_n(c['estimate'])}</td><td>[{_n(c['low'])}, {_n(c['high'])}]</td>"
        f"<td>[{_n(c['low_adjusted'])}, {_n(c['high_adjusted'])}]</td><td>{_n(c['p'], '.3g')}</td>"
        f"<td>{_n(c['p_adjusted'], '.3g')}</td><td>{_n(c['p_permutation'], '.3g')}</td>"
        f"<td>{esc(_verdict(c, doc))}</td></tr>" for c in rows)
    return f"<{heading}>{esc(title)}</{heading}>{note}<table>{head}{body}</table>"


SPLIT_NOTES = {"ood-colour": "target and distractors in hues held out of training",
               "ood-kind": "a bowl (a distractor kind held out of training) in every scene",
               "ood": "held-out hues and the held-out kind together"}


def _splits_html(results: dict[str, Any]) -> str:
    parts = []
    for split, doc in (results.get("splits") or {}).items():
        main = [e for e in doc["encoders"] if not e["ablation"]]
        bars = bc_pour_plots.outcome_bars(main, split)
        comparison = _comparison_html(doc["comparisons"], results, "main", "h3")
        parts.append(f"<h2>Held-out split: {esc(split)}</h2><p class='note'>The same agents (trained on the train "
                     f"split's demos) on {esc(split)} scenes: {esc(SPLIT_NOTES.get(split, ''))}.</p>"
                     f"{_table_html(doc['encoders'], f'{split}-', doc.get('design'))}{comparison}"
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
        f"of the 12 spheres in it. ± is the std over agents. {_frames_note(cfg)} Multiplicity: {esc(cfg.get('correction', 'holm'))} within each table's family. Stage times: {esc(timing)}.</p>"
        f"<h2>Table</h2>{_table_html(encoders, design_doc=doc.get('design'))}"
        "<p class='note'>Study A's own table (a different simulator and demos, for reference only): "
        "slots fine-tuned 0.61 ± 0.04 / 25.25 ± 2.95, slots not fine-tuned 0.46 ± 0.06 / 15.07 ± 2.24, "
        "DINOv2 0.55 ± 0.04 / 18.72 ± 1.78.</p>"
        f"{hypotheses_html(doc.get('hypotheses'))}{_comparison_html(doc.get('comparisons') or [], doc, 'main')}"
        f"{_pairs_html(doc.get('fine_tuning') or [], 'Fine-tuning comparison (SOLV rows)', FINE_TUNING_NOTE, doc, 'fine_tuning')}"
        f"{_pairs_html(doc.get('merge_pairs') or [], 'Merge comparison', MERGE_NOTE, doc, 'merge')}"
        f"{_splits_html(doc)}{merge_table_html(doc.get('merge'))}{row_merge_table_html(doc.get('row_merge'))}"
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
    console = Console()
    console.print(f"design: {doc['design']['text']}", markup=False)
    table = Table(title="bc-pour: success and mean reward over agents")
    for col in ("encoder", "size", "agents", "success", "95% (agents)", "mean reward", "95% (agents)"):
        table.add_column(col, justify="left" if col == "encoder" else "right")
    for e in doc["encoders"]:
        t = e["table"]
        table.add_row(e["name"] + (" *" if e["ablation"] else ""), str(e["size"]), str(t["seeds"]),
                      _pm(t["success_mean"], t["success_std"], 2), _ci(t["success_interval"]),
                      _pm(t["reward_mean"], t["reward_std"], 2), _ci(t["reward_interval"], 1))
    console.print(table)
    print_hypotheses(doc.get("hypotheses"), console)
    families_doc = doc.get("families") or {}
    for key, rows in [("main", doc.get("comparisons") or []), ("fine_tuning", doc.get("fine_tuning") or []),
                      ("merge", doc.get("merge_pairs") or []),
                      *(("main", d["comparisons"]) for d in (doc.get("splits") or {}).values())]:
        fam = families_doc.get(key) or {}
        for c in rows:
            if resolved(c):
                console.print(f"resolved ({fam.get('name')}, {fam.get('size')} tests, {fam.get('correction')}): "
                              f"{c['b']} − {c['a']} {c['figure']} [{c['split']}] {c['estimate']:+.3f} adjusted "
                              f"[{c['low_adjusted']:+.3f}, {c['high_adjusted']:+.3f}]", markup=False)
    for split, d in (doc.get("splits") or {}).items():
        sub = Table(title=f"bc-pour, held-out split {split}")
        for col in ("encoder", "success", "95% (agents)", "mean reward"):
            sub.add_column(col, justify="left" if col == "encoder" else "right")
        for e in d["encoders"]:
            t = e["table"]
            sub.add_row(e["name"] + (" *" if e["ablation"] else ""), _pm(t["success_mean"], t["success_std"], 2),
                        _ci(t["success_interval"]), _pm(t["reward_mean"], t["reward_std"], 2))
        console.print(sub)
