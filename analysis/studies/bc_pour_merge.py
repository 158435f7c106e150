"""bc-pour's merged-mask figures: how well the slot masks the policy's "where" grids come
from segment the demos, for the K recorded slots and for each merge count of the table
(4: `slots`/`slots_what`, 6 and 8: the slot-count ablation), and how stable the merge is.

Every figure is `analysis.episode_eval.segmentation_section` over the first episodes of
the demos run (the policy's training frames), pooled over their scored frames. Per row
with recorded slot sets (`slots`, the SOLV rows), `row_merges` scores the same way the sets
its seed-0 agent's evaluation episodes recorded: what that row's "where" grids came from.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from analysis.episode_eval import EvalOptions, segmentation_section
from analysis.errors import AnalysisError
from analysis.formatting import esc
from analysis.replay import open_episode, open_run
from recorder.errors import RecorderError

COUNTS: tuple[int, ...] = (4, 6, 8)
"""Merge counts scored (the `slots`, `slots6` and `slots8` representations)."""
VARIANTS: tuple[tuple[int, str], ...] = ((4, "occupied"),)
"""Other merges scored beside the policy's, as (count, merge name): the `slots_occupied` row's."""
EPISODES = 4
"""Demo episodes scored (the first by name): each count re-reads them, so keep it small."""
FIGURES: tuple[tuple[str, str], ...] = (
    ("object_fg_ari", "object FG-ARI"), ("fg_ari", "FG-ARI"), ("miou", "mIoU"),
)  # fmt: skip


def merge_figures(run_dir: Path, *, counts: tuple[int, ...] = COUNTS, episodes: int = EPISODES,
                  variants: tuple[tuple[int, str], ...] = VARIANTS, root: Path | None = None) -> dict[str, Any] | None:
    """Pooled segmentation of a run's first `episodes` episodes, unmerged, per merge count
    of the policy's merge and per (count, merge) of `variants`. `root`: the folder `run`
    is named from (an experiment's, so a moved folder's results still hold).

    Returns:
        None when no scored episode has slot masks; else `run`, `episodes` (files scored),
        `frames`, `unmerged` ({figure: mean}) and `merged`: one row per count with its
        figures, its `merge` name, `merge_changes` (fraction of consecutive slot frames
        whose partition changes, pooled over transitions) and `merge_partitions` (distinct,
        per episode).
    """
    settings = list(dict.fromkeys([*((n, "vector") for n in counts), *variants]))
    try:
        paths = open_run(run_dir, warn=False).episode_paths[:episodes]
    except (AnalysisError, OSError):
        return None
    per_count: dict[tuple[int, str], list[dict[str, Any]]] = {v: [] for v in settings}
    used: list[str] = []
    for path in paths:
        try:
            with open_episode(path) as ep:
                sections = [(v, segmentation_section(ep, EvalOptions(merge_to=v[0], merge=v[1]))) for v in settings]
        except (AnalysisError, RecorderError, OSError):
            continue
        if any(s is None or not s["frames"] for _, s in sections):
            continue
        used.append(path.name)
        for n, s in sections:
            per_count[n].append(s)
    if not used:
        return None
    first = per_count[settings[0]]
    return {
        "run": os.path.relpath(run_dir, root) if root is not None else str(run_dir),
        "episodes": used,
        "frames": sum(s["frames"] for s in first),
        "unmerged": {k: _pooled(first, k) for k, _ in FIGURES},
        "merged": [_merged_row(v, per_count[v]) for v in settings],
    }


def _pooled(sections: list[dict[str, Any]], key: str) -> float:
    x = np.concatenate([np.asarray(s["series"][key], np.float64) for s in sections])
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _merged_row(setting: tuple[int, str], sections: list[dict[str, Any]]) -> dict[str, Any]:
    transitions = sum(s["merge_transitions"] for s in sections)
    changed = sum(s["merge_changed"] for s in sections)
    return {
        "merge_to": setting[0],
        "merge": setting[1],
        **{k: _pooled(sections, f"merged_{k}") for k, _ in FIGURES},
        "merge_changes": changed / transitions if transitions else float("nan"),
        "merge_partitions": float(np.mean([s["merge_partitions"] for s in sections])),
    }


def _fmt(x: float) -> str:
    return "-" if x != x else f"{x:.3f}"


def merge_table_html(doc: dict[str, Any] | None) -> str:
    """The report's "Merged slot masks" section ('' without figures)."""
    if not doc:
        return ""
    head = "".join(f"<th>{esc(label)}</th>" for _, label in FIGURES)
    rows = ["<tr><td>unmerged (all recorded slots)</td>"
            + "".join(f"<td>{_fmt(doc['unmerged'][k])}</td>" for k, _ in FIGURES) + "<td>-</td><td>-</td></tr>"]
    for r in doc["merged"]:
        how = "" if r.get("merge", "vector") == "vector" else " (occupied + overlap merge)"
        rows.append(f"<tr><td>merged to {r['merge_to']}{how}</td>"
                    + "".join(f"<td>{_fmt(r[k])}</td>" for k, _ in FIGURES)
                    + f"<td>{_fmt(r['merge_changes'])}</td><td>{r['merge_partitions']:.1f}</td></tr>")
    return (
        "<h2>Merged slot masks</h2><p class='note'><b>Design</b>: unit: scored frame, pooled over the demo "
        "episodes; random levels: none sampled (one slot model, one demo run): descriptive figures, no "
        "interval.</p><p class='note'>The masks the slot representations are made of, "
        f"scored against the true segmentation on {len(doc['episodes'])} demo episode(s) of "
        f"{esc(doc['run'])} ({doc['frames']} frames): the recorded slots, and the slots merged as the "
        "policy merges them (agglomerative, cosine, complete linkage), and merged by the <code>slots_occupied</code> row's merge (empty slots set aside, cosine mixed with mask overlap). Partition changes: fraction of "
        "consecutive frames whose grouping of the recorded slots changes; partitions: distinct "
        "groupings per episode.</p>"
        f"<table><tr><th>masks</th>{head}<th>partition changes</th><th>partitions</th></tr>"
        f"{''.join(rows)}</table>"
    )


def row_merges(root: Path, encoders: list[dict[str, Any]], *, episodes: int = EPISODES) -> dict[str, Any]:
    """Per main-table row whose evaluation episodes record slot sets: `merge_figures` of its
    first agent's evaluation run, unmerged and merged to 4 by that row's policy's merge."""
    out = {}
    for e in encoders:
        if e["ablation"] or not e["seeds"]:
            continue
        merge = e.get("merge", "vector")
        counts, variants = ((4,), ()) if merge == "vector" else ((), ((4, merge),))
        doc = merge_figures(root / e["seeds"][0]["run"], counts=counts, episodes=episodes, variants=variants, root=root)
        if doc is not None:
            out[e["name"]] = doc
    return out


def row_merge_table_html(docs: dict[str, Any] | None) -> str:
    """The report's "Merged masks per row" section ('' without figures)."""
    if not docs:
        return ""
    head = "".join(f"<th>{esc(label)} unmerged</th><th>{esc(label)} merged to 4</th>" for _, label in FIGURES)
    rows = []
    for name, doc in docs.items():
        merged = doc["merged"][0]
        cells = "".join(f"<td>{_fmt(doc['unmerged'][k])}</td><td>{_fmt(merged[k])}</td>" for k, _ in FIGURES)
        rows.append(f"<tr><td>{esc(name)}</td><td>{esc(merged['merge'])}</td><td>{doc['frames']}</td>{cells}"
                    f"<td>{_fmt(merged['merge_changes'])}</td></tr>")
    return (
        "<h2>Merged masks per row</h2><p class='note'><b>Design</b>: unit: scored frame, pooled over the "
        "episodes; random levels: none sampled (agent seed 0 only, one encoder seed per row): descriptive "
        "figures, no interval.</p><p class='note'>Each row's slot sets as its seed-0 agent's evaluation "
        f"episodes recorded them (the first {EPISODES}; a set every policy query), scored against the true "
        "segmentation recorded at the same steps: all 8 masks, and merged to 4 as the row's policy merges "
        "them. Partition changes: fraction of consecutive queries whose grouping changes.</p>"
        f"<table><tr><th>row</th><th>merge</th><th>frames</th>{head}<th>partition changes</th></tr>{''.join(rows)}</table>"
    )
