"""Assembles report.html from a metrics document: tables, inlined plots, worst frames."""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any

import numpy as np

from analysis import plots
from analysis.batch import RunResults
from analysis.code_versions import code_warnings
from analysis.formatting import esc
from analysis.report_clips import clips_html
from analysis.thumbnails import thumbnail, worst_frames
from recorder.records import AFFORDANCES

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;margin:8px 0 18px;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0} td:first-child,th:first-child{text-align:left}
.warn{color:#a00} code{background:#f4f4f4;padding:1px 4px;font-size:12px}
figure{display:inline-block;margin:6px;vertical-align:top;width:220px;font-size:12px}
img.plot{max-width:100%;display:block;margin:8px 0}
.note{color:#555;font-size:13px}
.banner{background:#fde2e2;border:2px solid #c33;color:#800;padding:8px 12px;font-size:14px;font-weight:600}
"""


_RUN_NOTE = (
    '<p class="note">One run = one agent. Unit: episode; random levels: episode (top). '
    "Success: Wilson score interval; mean reward: t interval on the episodes, on the logit "
    "scale inside the task's documented reward range [0, 100] when every reward lies in it.</p>"
)
_SEED_NOTE = (
    '<p class="note">Intervals cluster at the agent seed (each run one cluster, its episodes '
    "the units; cluster-robust t on runs - 1 df, on the logit scale inside [0, 1] for success "
    "and the task's reward range): agents differ, so their episodes are not pooled as if "
    "independent. With few seeds the intervals are wide.</p>"
)


def _img(b64: str | None, alt: str) -> str:
    if b64 is None:
        return ""
    return f'<img class="plot" alt="{esc(alt)}" src="data:image/png;base64,{b64}">'


def _table(headers: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _ci(pair: list[float | None]) -> str:
    lo, hi = pair
    if lo is None or hi is None or not (np.isfinite(lo) and np.isfinite(hi)):
        return "-"
    return f"[{lo:.3g}, {hi:.3g}]"


def _runs_section(doc: dict[str, Any]) -> str:
    rows = []
    for r in doc["runs"]:
        ps = r["policy_summary"]
        rows.append(
            [
                r["path"], r["task"], r["policy"], r["encoder"] or "-", ps["episodes"],
                ps["success_rate"], _ci(ps["success_ci95"]), ps["mean_reward"],
                _ci(ps["reward_ci95"]), len(r["damaged"]), len(r["incomplete"]),
            ]
        )  # fmt: skip
    out = "<h2>Runs</h2>" + _RUN_NOTE + _table(
        ["run", "task", "policy", "encoder", "episodes", "success rate", "success 95% (Wilson)",
         "mean reward", "reward 95% (t)", "damaged (skipped)", "incomplete (skipped)"],
        rows,
    )  # fmt: skip
    for r in doc["runs"]:
        for d in r["damaged"]:
            out += (
                f'<p class="warn">skipped damaged episode {esc(d["path"])}: {esc(d["error"])}</p>'
            )
        for p in r["incomplete"]:
            out += f'<p class="warn">skipped incomplete episode {esc(p)} (never finished)</p>'
    out += _groups_section(doc["groups"])
    groups = [g for g in doc["groups"] if g["seeds"] > 1]
    if groups:
        out += "<h3>Across seeds (one run = one agent seed)</h3>" + _SEED_NOTE + _table(
            ["group", "task | policy | encoder", "seeds", "success mean", "success std (ddof 1)",
             "success 95% (agent level)", "reward mean", "reward std", "reward 95% (agent level)",
             "design"],
            [[g.get("group", "-"), g["key"], g["seeds"], g["success_mean"], g["success_std"],
              _ci(g.get("success_interval") or [None, None]), g["reward_mean"], g["reward_std"],
              _ci(g.get("reward_interval") or [None, None]), g.get("design", "-")] for g in groups],
        )  # fmt: skip
    return out


def _groups_section(groups: list[dict[str, Any]]) -> str:
    """Which runs were pooled as seeds and how the other groups' configs differ (2+ groups)."""
    if len(groups) < 2:
        return ""
    rows = [[g.get("group", "-"), g["key"], ", ".join(g["runs"]), len(g["runs"]),
             "; ".join(g.get("differs_in") or []) or ("(the reference)" if g.get("group") == 1 else "-")]
            for g in groups]  # fmt: skip
    return (
        "<h3>Groups of runs</h3>"
        '<p class="note">Runs are pooled as seeds of one agent only when their recorded configs '
        "differ in seeds alone; runs that differ otherwise are each their own group, never "
        "pooled. Each group's difference is against group 1.</p>"
        + _table(["group", "task | policy | encoder", "runs", "seeds", "differs in (group 1 vs this)"], rows)
    )


def _code_banner(doc: dict[str, Any]) -> str:
    """A banner for a report made from uncommitted code or code of unknown version."""
    lines = code_warnings(doc.get("code"))
    if not lines:
        return ""
    return (
        f'<p class="banner">{"<br>".join(esc(line) for line in lines)}<br>'
        '<span style="font-weight:400">Nobody can check this code out again: regenerate the '
        "report from committed code before relying on it.</span></p>"
    )


def _episodes_section(doc: dict[str, Any]) -> str:
    keys = ["reward", "length", "time_to_first_sphere_s", "time_to_first_object_at_goal_s",
            "action_speed_rms", "action_accel_rms", "action_jerk_rms"]  # fmt: skip
    rows = [
        [f"{Path(e['run']).name}/{Path(e['path']).name}", e["episode"]["seed"],
         "yes" if e["episode"]["success"] else "no", *[e["episode"].get(k) for k in keys],
         (e.get("segmentation") or {}).get("object_fg_ari")]
        for e in doc["episodes"]
    ]  # fmt: skip
    return "<h2>Episodes</h2>" + _table(
        ["episode", "seed", "success", *keys, "object FG-ARI"], rows
    )


def _segmentation_section(doc: dict[str, Any]) -> str:
    runs = [r for r in doc["runs"] if r.get("segmentation")]
    if not runs:
        return (
            '<h2>Segmentation</h2><p class="note">no slot masks recorded in these runs: '
            "no segmentation metrics.</p>"
        )
    keys = ["ari", "fg_ari", "object_fg_ari", "miou", "robot_iou", "split_mean", "merged_mean"]
    rows = [
        [r["path"], r["segmentation"]["frames"], *[r["segmentation"][k] for k in keys]]
        for r in runs
    ]
    merged_keys = ["merged_object_fg_ari", "merged_fg_ari", "merged_miou", "merge_changes",
                   "merge_partitions"]  # fmt: skip
    merged_rows = [
        [r["path"], r["segmentation"].get("merge_to", "-"),
         *[r["segmentation"].get(k, "-") for k in merged_keys]]
        for r in runs
    ]  # fmt: skip
    return (
        "<h2>Segmentation (slot masks vs true segmentation)</h2>"
        '<p class="note">ARI: all pixels. FG-ARI: pixels with true id &ge; 2 (robot and '
        "objects; background 0 and table 1 excluded). Object FG-ARI: ids &ge; 3 (objects "
        "only; robot excluded too). mIoU: objects matched one-to-one to slots (Hungarian on "
        "IoU of argmax masks). Split: objects with &ge; 2 slots holding &ge; 20% of their "
        "pixels; merged: objects sharing their majority slot. Frame-weighted means.</p>"
        + _table(["run", "frames", *keys], rows)
        + "<h3>Merged slots (as the policy merges them)</h3>"
        '<p class="note">The same figures for the slots merged to N (agglomerative, cosine, '
        "complete linkage; the masks the policy's \"where\" grids come from). Merge changes: "
        "fraction of consecutive slot frames whose partition of the recorded slots changes "
        "(pooled over episodes); partitions: distinct partitions per episode (mean).</p>"
        + _table(["run", "N", *merged_keys], merged_rows)
        + _img(plots.segmentation_over_time(doc["episodes"]), "segmentation over time")
        + _img(plots.segmentation_per_episode(doc["episodes"]), "segmentation per episode")
    )


def _affordance_section(doc: dict[str, Any]) -> str:
    runs = [r for r in doc["runs"] if r.get("affordance")]
    if not runs:
        return ""
    rows = []
    for r in runs:
        a = r["affordance"]
        rows.append([r["path"], a["n"], a["macro_recall"], a["macro_precision"], a["macro_f1"],
                     a["macro_accuracy"], a["unmatched_slots"],
                     ", ".join(f"{t:.2f}" for t in a["thresholds"])])  # fmt: skip
    out = (
        "<h2>Affordances</h2>"
        '<p class="note">Rows: slots matched to an object (Hungarian on mask IoU); target = '
        f"that object's labels ({', '.join(AFFORDANCES)}). Macro figures skip undefined labels.</p>"
        + _table(
            [
                "run",
                "slots scored",
                "recall",
                "precision",
                "F1",
                "accuracy",
                "unmatched slots",
                "thresholds",
            ],
            rows,
        )  # fmt: skip
        + _img(plots.affordance_f1(runs), "per-affordance F1")
    )
    for r in runs:
        note = r["affordance"].get("threshold_note")
        out += f"<h4>{esc(r['path'])}</h4>" + (f'<p class="note">{esc(note)}</p>' if note else "")
        out += _img(plots.confusion_matrices(r), "confusion matrices")
    return out


def _latent_section(doc: dict[str, Any], results: list[RunResults]) -> str:
    runs = [r for r in doc["runs"] if r.get("latents")]
    slot_pts = [
        (np.asarray(e.get("slot_points") or [], np.float64), e["episode"]["success"], e["path"])
        for r in results
        for e in r.episodes
    ]
    slot_img = plots.latent_pca(slot_pts, "slot vectors")
    if not runs and slot_img is None:
        return ""
    rows = [
        [r["path"], name, s["n"], s["n_nonfinite"], s["kl_mean"], s["bce"], s["active_dims"]]
        for r in runs
        for name, s in r["latents"].items()
    ]
    out = "<h2>Latents</h2>" + _table(
        ["run", "latent", "frames", "non-finite (excluded)", "KL (sum over dims)", "BCE (sum)",
         "active dims"], rows
    )  # fmt: skip
    names = sorted({n for r in runs for n in r["latents"]})
    for name in names:
        pts = [
            (
                np.asarray(e["latents"][name]["points"], np.float64),
                e["episode"]["success"],
                e["path"],
            )
            for r in results
            for e in r.episodes
            if name in (e.get("latents") or {})
        ]
        out += _img(plots.latent_pca(pts, f"VAE latent {name}"), name)
    return out + _img(slot_img, "slot vectors")


def _worst_section(doc: dict[str, Any], results: list[RunResults], worst: int) -> str:
    rows = {e["path"]: e["affordance"] for r in results for e in r.episodes if e.get("affordance")}
    items = worst_frames(doc, rows, limit=worst)
    if not items:
        return ""
    out = "<h2>Worst frames</h2>"
    for kind in dict.fromkeys(i["kind"] for i in items):
        out += f"<h3>{esc(kind)}</h3>"
        for it in (i for i in items if i["kind"] == kind):
            b64, cam = thumbnail(it["path"], it["t"])
            out += (
                f'<figure><img alt="frame" src="data:image/png;base64,{b64}">'
                f"<figcaption>{esc(Path(it['path']).name)} t={it['t']:.2f}s ({esc(cam)})<br>"
                f"{esc(it['why'])}<br><code>{esc(it['view'])}</code></figcaption></figure>"
            )
    return out


def render_html(
    doc: dict[str, Any],
    results: list[RunResults],
    *,
    worst: int = 8,
    logs: dict[str, list[dict[str, Any]]] | None = None,
) -> str:
    """The whole report page (self-contained: every image and clip is a data: URI)."""
    body = [
        "<h1>rolldeck report</h1>",
        _code_banner(doc),
        f'<p class="note">generated {datetime.datetime.now().isoformat(timespec="seconds")} '
        f"from {len(doc['episodes'])} episode(s); every figure comes from these recordings "
        "(see metrics.json for per-episode values and paths).</p>",
        _runs_section(doc),
        _img(plots.outcome_bars(doc["runs"]), "success and reward per run"),
        _img(plots.reward_per_episode(doc["episodes"]), "reward per episode"),
        _segmentation_section(doc),
        _affordance_section(doc),
        _latent_section(doc, results),
    ]
    if logs:
        body.append("<h2>Training curves</h2>" + _img(plots.training_curves(logs), "training"))
    body.append(_worst_section(doc, results, worst))
    body.append(clips_html(doc))
    body.append(_episodes_section(doc))
    return (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>rolldeck report</title>'
        f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>"
    )
