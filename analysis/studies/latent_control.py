"""Study B's control table and report from a latent-control folder (`rolldeck experiment latent-control`).

Every number comes from the files the folder's manifest (`experiment.json`, its
`LatentControlLayout`) lists, read back through replay:

- outcome per evaluation episode: the last step's `distance:<object>` reward terms (true
  object-to-goal distances, m); success = every object within `GOAL_TOLERANCE`; pushes =
  the `push:` events that are not a stop;
- latent distances: ||z - z_goal|| of the recorded latent means (`/perception/latent/<vae>`
  on every decision step, `<vae>_goal` once); the planner's predicted next latent
  (`<vae>_predicted`) against the next decision's latent gives its on-policy prediction error;
- learning curves from the agents' training-run files, VAE losses from the VAE's, the
  transition model's held-out error from the JSON its training wrote.

Design (stated at the top of every table): the unit of analysis is the rollout (one scene of
one seed of a row); the random levels are the row's seed (an agent's training seed, the
planner's or random pushes' sampling seed: the top level, at which every interval and test
clusters) and the scene within it. Success and final distance per row are the mean over
rollouts with the cluster-robust t interval at the seed (success on the logit scale, inside
[0, 1]). Rows are paired by (seed index, scene seed): every row ran the same scene seeds;
the expert, deterministic, ran once and is paired with every seed of the others (its one run
shared by every cluster: `analysis.studies.paired`). Every comparison of every object count
is one family (the config's `correction`, Holm by default); only that family's adjustment
calls a comparison resolved. The folder's pre-registered hypotheses (`planner - random` on
success by default) are judged on every object count pooled (units: count x scene within
seed index) by `analysis.studies.verdicts`; everything else is exploratory.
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
from scipy.stats import spearmanr

from analysis.formatting import esc, json_safe
from analysis.output_files import replace_files
from analysis.replay import Episode, open_episode, open_run
from analysis.studies import latent_control_plots as plots
from analysis.studies.latent_control_stats import (
    METRICS,
    comparisons,
    design,
    hypothesis_tests,
)
from analysis.studies.manifest import LatentControlLayout, read_layout
from analysis.studies.paired import (
    estimate,
    family_doc,
    family_rows,
    resolved,
)
from analysis.studies.verdicts import (
    family_note,
    hypotheses_html,
    judge_study,
    print_hypotheses,
)
from analysis.training_runs import read_training_run

GOAL_TOLERANCE = 0.05
"""Metres: an object is at its goal within this distance (per-object score >= 0.5)."""


def push_events(ep: Episode) -> list[tuple[int, dict[str, Any]]]:
    """(step position, fields) of every `push:` event of an episode."""
    out = []
    for i, step in enumerate(ep.steps()):
        for event in step.events:
            parts = event.split(":")
            if parts[0] != "push":
                continue
            if parts[1:] == ["stop"]:
                out.append((i, {"stop": True}))
            elif len(parts) == 6:
                out.append((i, {"stop": False, "object": int(parts[1]), "a": [float(v) for v in parts[4].split(",")],
                                "b": [float(v) for v in parts[5].split(",")]}))
    return out


def episode_outcome(ep: Episode) -> dict[str, Any]:
    """One evaluation episode's outcome and, where recorded, its latent distances."""
    steps = list(ep.steps())
    last = steps[-1]
    dist = np.array([v for k, v in sorted(last.reward_terms.items()) if k.startswith("distance:")])
    events = push_events(ep)
    out: dict[str, Any] = {
        "seed": ep.info.seed, "index": ep.info.episode_index, "file": ep.path.name,
        "success": bool(np.all(dist <= GOAL_TOLERANCE)), "task_success": bool(ep.summary and ep.summary.success),
        "final_distance": float(dist.mean()), "max_distance": float(dist.max()),
        "start_distance": float(np.mean([v for k, v in steps[0].reward_terms.items() if k.startswith("distance:")])),
        "pushes": sum(1 for _, e in events if not e["stop"]), "reward": float(last.reward)}
    enc = ep.info.encoder
    if enc:
        current = [(t, lat.mean.astype(np.float64)) for t, lat in ep.iter_latents(enc)]
        goal = [lat.mean.astype(np.float64) for _, lat in ep.iter_latents(f"{enc}_goal")]
        if current and goal:
            g = goal[0]
            out["latent_distance"] = [float(np.linalg.norm(z - g)) for _, z in current]
            times = ep.step_times()
            out["true_distance"] = [float(np.mean([v for k, v in steps[int(np.searchsorted(times, t))].reward_terms.items()
                                                   if k.startswith("distance:")])) for t, _ in current]
            predicted = {int(t): lat.mean.astype(np.float64) for t, lat in ep.iter_latents(f"{enc}_predicted")}
            pairs = [(predicted[int(t0)], z1) for (t0, _), (_, z1) in zip(current, current[1:], strict=False)
                     if int(t0) in predicted]
            if pairs:
                out["prediction_sq_error"] = [float(np.sum((p - z) ** 2)) for p, z in pairs]
                out["predicted_distance"] = [float(np.linalg.norm(p - g)) for p, _ in pairs]
                out["achieved_distance"] = [float(np.linalg.norm(z - g)) for _, z in pairs]
    return out


def run_outcomes(run_dir: Path) -> list[dict[str, Any]]:
    """Every finished episode of an evaluation run, in scene-seed order."""
    out = []
    for path in open_run(run_dir).episode_paths:
        with open_episode(path) as ep:
            out.append(episode_outcome(ep))
    return sorted(out, key=lambda e: e["seed"])


def _summary(per_seed: dict[int, list[dict[str, Any]]]) -> dict[str, Any]:
    episodes = [e for eps in per_seed.values() for e in eps]
    if not episodes:
        return {"episodes": 0}
    rates = [float(np.mean([e["success"] for e in eps])) for eps in per_seed.values() if eps]
    dists = [float(np.mean([e["final_distance"] for e in eps])) for eps in per_seed.values() if eps]
    row = {s: eps for s, eps in per_seed.items() if eps}
    estimates = {m: estimate(row, m, bounds=bounds).to_json() for m, bounds in METRICS.items()}
    return {"episodes": len(episodes), "seeds": len(rates),
            "success_rate": float(np.mean(rates)), "success_std": float(np.std(rates, ddof=1)) if len(rates) > 1 else None,
            "success_interval": [estimates["success"]["low"], estimates["success"]["high"]], "estimates": estimates,
            "task_success_rate": float(np.mean([e["task_success"] for e in episodes])),
            "final_distance": float(np.mean(dists)),
            "final_distance_median": float(np.median([e["final_distance"] for e in episodes])),
            "final_distance_std": float(np.std(dists, ddof=1)) if len(dists) > 1 else None,
            "start_distance": float(np.mean([e["start_distance"] for e in episodes])),
            "pushes": float(np.mean([e["pushes"] for e in episodes]))}


def latent_metric(episodes: list[dict[str, Any]], near: float = GOAL_TOLERANCE) -> dict[str, Any]:
    """How well the latent distance to the goal tracks the true mean distance, over every
    recorded decision: Spearman's rho over all of them and over those nearer than `near`."""
    lat = np.array([x for e in episodes for x in e.get("latent_distance", [])])
    true = np.array([x for e in episodes for x in e.get("true_distance", [])])
    out: dict[str, Any] = {"decisions": int(len(lat)), "near_decisions": int(np.sum(true < near))}
    for key, sel in (("spearman_all", np.ones(len(lat), bool)), ("spearman_near", true < near)):
        ok = sel.sum() > 2 and np.ptp(lat[sel]) > 0 and np.ptp(true[sel]) > 0
        out[key] = float(spearmanr(lat[sel], true[sel]).statistic) if ok else None
    return out


def _vae(root: Path, checkpoint: str) -> dict[str, Any]:
    facts, rows = read_training_run(root / Path(checkpoint).with_suffix(".train.mcap"))
    return {"epochs": len(rows), "val_loss": rows[-1].get("val/loss") if rows else None,
            "train_frames": facts.get("train_frames"), "val_frames": facts.get("val_frames"),
            "curve": [r.get("val/loss") for r in rows]}


def _curves(root: Path, agents: dict[int, str]) -> list[list[dict[str, Any]]]:
    out = []
    for agent in agents.values():
        path = root / Path(agent).with_suffix(".train.mcap")
        if path.is_file():
            out.append(read_training_run(path)[1])
    return out


def compute(root: Path) -> dict[str, Any]:
    """The results document (what results.json holds)."""
    manifest, lay = read_layout(root, LatentControlLayout)
    counts, outcomes = [], {}
    for n, entry in lay.counts.items():
        rows = {row: {s: run_outcomes(root / run) for s, run in runs.items() if (root / run).is_dir()}
                for row, runs in entry.runs.items()}
        outcomes[n] = {row: {s: eps for s, eps in per_seed.items() if eps} for row, per_seed in rows.items()}
        outcomes[n] = {row: per_seed for row, per_seed in outcomes[n].items() if per_seed}
        transition_file = root / Path(entry.transition).with_suffix(".json")
        planner_eps = [e for eps in rows.get("planner", {}).values() for e in eps]
        sq = [x for e in planner_eps for x in e.get("prediction_sq_error", [])]
        latent_eps = [e for row in ("planner", "rl-latent", "rl-oracle") for eps in rows.get(row, {}).values() for e in eps]
        counts.append({
            "n_objects": n, "vae": _vae(root, entry.vae),
            "transition": json.loads(transition_file.read_text()) if transition_file.is_file() else None,
            "on_policy_prediction_mse": float(np.mean(sq)) if sq else None,
            "latent_metric": latent_metric(latent_eps),
            "rows": {row: _summary(per_seed) for row, per_seed in rows.items()},
            "episodes": {row: {str(s): eps for s, eps in per_seed.items()} for row, per_seed in rows.items()},
            "learning": {row: _curves(root, agents) for row, agents in entry.agents.items()},
            "runs": {row: runs for row, runs in entry.runs.items()}})
    correction = str(manifest.config.get("correction", "holm"))
    family, meta = comparisons(outcomes, correction)
    tested = family_rows(family, meta)
    for c in counts:
        c["comparisons"] = [r for r in tested if r["n_objects"] == c["n_objects"]]
    hypotheses = judge_study(manifest, hypothesis_tests(outcomes), correction=correction,
                             name="latent-control pre-registered hypotheses (object counts pooled)")
    return {"experiment": manifest.experiment, "config": manifest.config, "stages": manifest.stages_json(),
            "goal_tolerance": GOAL_TOLERANCE, "rows": list(LatentControlLayout.ROWS), "design": design(outcomes),
            "families": {"comparisons": family_doc(family)}, "hypotheses": hypotheses, "counts": counts}


_CSS = ("body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;"
        "margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f3f3f3}"
        ".note{color:#444;max-width:950px}img.plot{max-width:100%;display:block;margin:1em 0}")
LABELS = {"planner": "CEM planner (latent model)", "rl-latent": "PPO, latent reward", "rl-oracle": "PPO, true reward",
          "planner-oracle": "CEM on true positions (privileged)",
          "expert": "scripted expert (privileged)", "random": "random pushes"}


def _f(x: Any, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _span(lo: float | None, hi: float | None) -> str:
    return "–" if lo is None or hi is None else f"{_f(lo)}–{_f(hi)}"


def _cm(x: Any, scale: float = 100.0) -> Any:
    return None if x is None else scale * x


def _design_note(doc: dict[str, Any]) -> str:
    return f"<p class='note'><b>Design</b>: {esc(doc['design']['text'])}.</p>" if doc.get("design") else ""


def _table(doc: dict[str, Any]) -> str:
    head = ("<tr><th>objects</th><th>row</th><th>success (all within 5 cm)</th><th>success 95% (clustered at seed)</th>"
            "<th>task success</th><th>final distance, cm</th><th>median, cm</th><th>start, cm</th><th>pushes</th><th>episodes</th></tr>")
    body = []
    for c in doc["counts"]:
        for row in doc["rows"]:
            r = c["rows"].get(row) or {}
            if not r.get("episodes"):
                continue
            lo, hi = r["success_interval"]
            body.append(f"<tr><td>{c['n_objects']}</td><td style='text-align:left'>{esc(LABELS.get(row, row))}</td>"
                        f"<td>{_f(r['success_rate'])} ± {_f(r['success_std'])}</td><td>{_span(lo, hi)}</td>"
                        f"<td>{_f(r['task_success_rate'])}</td>"
                        f"<td>{_f(100 * r['final_distance'], 1)} ± {_f(_cm(r['final_distance_std']), 1)}</td>"
                        f"<td>{_f(100 * r['final_distance_median'], 1)}</td><td>{_f(100 * r['start_distance'], 1)}</td><td>{_f(r['pushes'], 1)}</td>"
                        f"<td>{r['episodes']} ({r['seeds']} seed{'s' if r['seeds'] > 1 else ''})</td></tr>")
    return (f"{_design_note(doc)}<p class='note'>± is the std over seeds (– with one seed); the interval is the mean "
            "over rollouts with the cluster-robust t interval at the seed (seeds − 1 df; on the logit scale, inside "
            "[0, 1]); with one seed there is none.</p>"
            f"<table>{head}{''.join(body)}</table>")


def _comparison_table(doc: dict[str, Any]) -> str:
    rows = []
    for c in doc["counts"]:
        for x in c["comparisons"]:
            scale, unit = (100, " cm") if x["figure"] == "final_distance" else (1, "")
            verdict = "exploratory" + (", resolved" if resolved(x) else "")
            rows.append(f"<tr><td>{c['n_objects']}</td><td style='text-align:left'>{esc(x['b'])} − {esc(x['a'])}</td>"
                        f"<td>{esc(x['figure'])}</td><td>{x['n_units']}</td><td>{x['n_clusters']}</td>"
                        f"<td>{_f(_cm(x['estimate'], scale))}{unit}</td>"
                        f"<td>{_f(_cm(x['low'], scale))} … {_f(_cm(x['high'], scale))}</td>"
                        f"<td>{_f(_cm(x['low_adjusted'], scale))} … {_f(_cm(x['high_adjusted'], scale))}</td>"
                        f"<td>{_f(x['p'], 3)}</td><td>{_f(x['p_adjusted'], 3)}</td><td>{_f(x['p_permutation'], 3)}</td>"
                        f"<td>{esc(x['test'])}</td><td>{esc(verdict)}</td></tr>")
    fam = (doc.get("families") or {}).get("comparisons")
    return (f"{_design_note(doc)}<p class='note'>Pairs are (seed, scene); the expert is paired with every seed. "
            f"{family_note(fam) if fam else ''}</p>"
            "<table><tr><th>objects</th><th>B − A</th><th>figure</th><th>pairs</th><th>seeds</th><th>difference</th>"
            "<th>95% interval</th><th>adjusted interval</th><th>p</th><th>p (adjusted)</th><th>sign-flip p</th>"
            f"<th>test</th><th>verdict</th></tr>{''.join(rows)}</table>")


def _models_table(doc: dict[str, Any]) -> str:
    rows = []
    for c in doc["counts"]:
        t = (c.get("transition") or {}).get("val") or {}
        m = c.get("latent_metric") or {}
        rows.append(f"<tr><td>{c['n_objects']}</td><td>{_f(c['vae']['val_loss'], 1)}</td>"
                    f"<td>{_f(m.get('spearman_all'))} ({m.get('decisions', 0)})</td>"
                    f"<td>{_f(m.get('spearman_near'))} ({m.get('near_decisions', 0)})</td>"
                    f"<td>{c['vae']['train_frames']}/{c['vae']['val_frames']}</td><td>{_f(t.get('mse'), 4)}</td>"
                    f"<td>{_f(t.get('no_change_mse'), 4)}</td><td>{_f(t.get('ratio'))}</td>"
                    f"<td>{int(t.get('transitions') or 0)}</td><td>{_f(c['on_policy_prediction_mse'], 4)}</td></tr>")
    return ("<table><tr><th>objects</th><th>VAE val loss</th><th>ρ(latent, true distance), all decisions</th>"
            "<th>ρ within 5 cm</th><th>VAE frames train/val</th><th>transition mse "
            "(held out)</th><th>no-change mse</th><th>ratio</th><th>held-out pushes</th><th>on-policy mse "
            f"(planner)</th></tr>{''.join(rows)}</table>")


def claim(doc: dict[str, Any]) -> str:
    """Study B's claim, restated: does control quality fall with object count as the VAE loss rises?"""
    pts = [(c["n_objects"], c["vae"]["val_loss"], (c["rows"].get("planner") or {}).get("success_rate"))
           for c in doc["counts"]]
    pts = [p for p in pts if p[1] is not None and p[2] is not None]
    if len(pts) < 2:
        return "fewer than two object counts with a planner row: the claim is not tested here."
    loss_up = all(b[1] > a[1] for a, b in zip(pts, pts[1:], strict=False))
    success_down = all(b[2] <= a[2] for a, b in zip(pts, pts[1:], strict=False))
    desc = "; ".join(f"{n} object(s): VAE val loss {loss:.1f}, planner success {s:.2f}" for n, loss, s in pts)
    return (f"{desc}. The VAE loss {'rises' if loss_up else 'does not rise monotonically'} with the object count and "
            f"planner success {'falls' if success_down else 'does not fall monotonically'} with it.")


def render_html(root: Path, doc: dict[str, Any]) -> str:
    """The self-contained report page (every image a data: URI)."""
    img = lambda b64, alt: "" if not b64 else f"<img class='plot' alt='{esc(alt)}' src='data:image/png;base64,{b64}'>"  # noqa: E731
    cfg = doc.get("config") or {}
    stages = "".join(f"<tr><td>{esc(k)}</td><td>{v['seconds']:,.1f}</td><td>{v['runs']}</td></tr>"
                     for k, v in doc["stages"].items())
    total = sum(v["seconds"] for v in doc["stages"].values())
    recon = "".join(img(plots.reconstructions(root, c), f"current/goal/predicted {c['n_objects']}") for c in doc["counts"])
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>latent-control: {esc(root.name)}</title>"
        f"<style>{_CSS}</style></head><body><h1>Study B: pushing on VAE latents, 1–3 objects</h1>"
        f"<p class='note'>{esc(str(root))}: {esc(str(cfg.get('preset', '')))} preset. Every row pushes with the macro "
        f"actions of <code>rolldeck/PushMacro-v0</code> (object k of the top camera's mask, 16 directions, 3–24 cm) "
        f"on the same {cfg.get('eval_episodes')} scene seeds, {cfg.get('seeds')} seed(s) per learned or random row. "
        f"The planner is CEM over a latent transition model trained on {cfg.get('collect_episodes')} random-push "
        f"episodes per count; the PPO agents (stable-baselines3, {cfg.get('rl_timesteps')} pushes each) see "
        f"[z, z_goal, object centroids]. The expert uses the true object positions. Success: every object within "
        f"{100 * doc['goal_tolerance']:.0f} cm of its goal; task success: the push task's own (mean score ≥ 0.5).</p>"
        f"<h2>Control table</h2>{_table(doc)}{img(plots.outcome_bars(doc), 'outcomes')}"
        f"{hypotheses_html(doc.get('hypotheses'))}<h2>Paired comparisons</h2>{_comparison_table(doc)}"
        f"<h2>Study B's claim, restated</h2><p class='note'>{esc(claim(doc))}</p>{img(plots.claim_plot(doc), 'claim')}"
        "<h2>Models</h2><p class='note'><b>Design</b>: unit: one model per object count (one VAE and one "
        "transition model, one training seed each; their errors pooled over held-out frames and pushes): "
        f"descriptive figures, no interval.</p>{_models_table(doc)}<p class='note'>Transition mse: squared error of the predicted next latent "
        f"mean, summed over dimensions, on held-out collect episodes; no-change: the same for predicting z_next = z; "
        f"on-policy: the planner's recorded predictions against the next recorded latent. ρ: Spearman correlation "
        f"of the latent distance to the goal with the true mean object-to-goal distance at every recorded decision "
        f"of the latent rows (decisions in brackets): the planner and the latent reward can only work where it is "
        f"high.</p>"
        f"<h2>RL learning curves</h2>{img(plots.learning_curves(doc), 'learning curves')}"
        f"<h2>Latent distance per push (planner)</h2>{img(plots.distance_curves(doc), 'distance curves')}"
        f"<h2>Planner: predicted vs achieved latent distance</h2>{img(plots.planner_costs(doc), 'planner costs')}"
        f"<h2>Current, goal and predicted reconstructions</h2>{recon}"
        f"<h2>Stage timings</h2><table><tr><th>stage</th><th>seconds</th><th>runs</th></tr>{stages}"
        f"<tr><td>total</td><td>{total:,.1f}</td><td></td></tr></table>"
        "<p class='note'>Every number is in results.json, recomputed from the recordings.</p></body></html>")


def write_report(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Writes `report.html` and `results.json` into the experiment folder; returns the results."""
    root = Path(root).resolve()
    doc = compute(root)
    replace_files(root, {"results.json": json.dumps(json_safe(doc), indent=1) + "\n",
                         "report.html": render_html(root, doc)})
    return doc


def print_table(doc: dict[str, Any]) -> None:
    """The control table on the terminal."""
    console = Console(width=120)
    console.print(f"design: {doc['design']['text']}", markup=False)
    table = Table(title="latent-control: success (every object within 5 cm), final distance, pushes")
    for col in ("obj", "row", "success", "95% (seeds)", "final cm", "pushes", "episodes"):
        table.add_column(col, justify="right")
    for c in doc["counts"]:
        for row in doc["rows"]:
            r = c["rows"].get(row) or {}
            if r.get("episodes"):
                lo, hi = r["success_interval"]
                table.add_row(str(c["n_objects"]), row, f"{r['success_rate']:.2f} ± {_f(r['success_std'])}",
                              _span(lo, hi), f"{100 * r['final_distance']:.1f}", f"{r['pushes']:.1f}",
                              str(r["episodes"]))
    console.print(table)
    print_hypotheses(doc.get("hypotheses"), console)
