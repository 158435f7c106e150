"""Per-run and per-group figures from evaluated episodes: the content of `metrics.json`.

Every figure names the recordings it came from (run folder and episode files). Runs are
grouped as seeds of one config only when their configs differ in seeds alone
(`analysis.stats.identity`); every other group says how it differs from the first. A run's
intervals treat its episodes as the top random level (one run = one agent); a group's
cluster at the agent seed, each run one cluster (`analysis.metrics.stats.seed_table`), and
both say so in words (`design`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from analysis.batch import RunResults
from analysis.episode_eval import MERGE_KEYS, SEG_KEYS, affordance_scores
from analysis.metrics.affordance import tune_thresholds
from analysis.metrics.latent import latent_statistics
from analysis.metrics.stats import mean_std, policy_summary, reward_bounds, seed_table
from analysis.stats.identity import config_difference, config_identity
from recorder.errors import RecorderError
from recorder.records import AFFORDANCES

METRICS_FORMAT = "rolldeck.metrics"
METRICS_VERSION = 1


def _numeric_summary(values: Sequence[Any]) -> dict[str, float | int]:
    x = np.asarray([v for v in values if isinstance(v, int | float) and v is not None], np.float64)
    x = x[np.isfinite(x)] if x.size else x
    mean, std = mean_std(x.tolist())
    return {"mean": mean, "std": std, "n": int(x.size), "missing": len(values) - int(x.size)}


def _pooled_segmentation(episodes: list[dict[str, Any]]) -> dict[str, Any] | None:
    segs = [e["segmentation"] for e in episodes if e.get("segmentation")]
    if not segs:
        return None
    out: dict[str, Any] = {"episodes": len(segs), "frames": sum(s["frames"] for s in segs)}
    for key in SEG_KEYS:
        x = np.concatenate([np.asarray(s["series"][key], np.float64) for s in segs])
        ok = x[np.isfinite(x)]
        out[key] = float(ok.mean()) if ok.size else float("nan")
        out[f"{key}_undefined_frames"] = int(x.size - ok.size)
    for key in ("split", "merged"):
        x = np.concatenate([np.asarray(s["series"][key], np.float64) for s in segs])
        out[f"{key}_mean"] = float(x.mean()) if x.size else float("nan")
    with_merge = [s for s in segs if "merge_transitions" in s]
    if with_merge:  # pooled over transitions; distinct partitions: the mean per episode
        changed = sum(s["merge_changed"] for s in with_merge)
        transitions = sum(s["merge_transitions"] for s in with_merge)
        out["merge_to"] = with_merge[0]["merge_to"]
        out["merge_changes"] = changed / transitions if transitions else float("nan")
        out["merge_transitions"] = transitions
        out["merge_partitions"] = float(np.mean([s["merge_partitions"] for s in with_merge]))
    return out


def _rows(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    rows: dict[str, Any] = {"y_true": [], "y_prob": [], "unmatched_slots": 0}
    for e in episodes:
        a = e.get("affordance")
        if a:
            rows["y_true"].extend(a["y_true"])
            rows["y_prob"].extend(a["y_prob"])
            rows["unmatched_slots"] += a["unmatched_slots"]
    return rows


def _affordance(
    episodes: list[dict[str, Any]], val_fraction: float | None
) -> dict[str, Any] | None:
    with_rows = [e for e in episodes if e.get("affordance")]
    if not with_rows:
        return None
    out: dict[str, Any] = {"labels": list(AFFORDANCES)}
    thresholds = None
    test = with_rows
    if val_fraction:
        n_val = max(1, math.ceil(val_fraction * len(with_rows)))
        if n_val >= len(with_rows):
            out["threshold_note"] = (
                f"not tuned: {len(with_rows)} episode(s) with predictions, need more than {n_val}"
            )
        else:
            val, test = with_rows[:n_val], with_rows[n_val:]
            v = _rows(val)
            k = len(AFFORDANCES)
            thresholds = tune_thresholds(
                np.asarray(v["y_true"]).reshape(-1, k), np.asarray(v["y_prob"]).reshape(-1, k)
            )
            out["validation_episodes"] = [e["path"] for e in val]
    rows = _rows(test)
    out.update(affordance_scores(rows, thresholds=thresholds))
    out["unmatched_slots"] = rows["unmatched_slots"]
    out["scored_episodes"] = [e["path"] for e in test]
    return out


def _latents(episodes: list[dict[str, Any]]) -> dict[str, Any] | None:
    names = sorted({n for e in episodes for n in (e.get("latents") or {})})
    if not names:
        return None
    out: dict[str, Any] = {}
    for name in names:
        parts = [e["latents"][name] for e in episodes if name in (e.get("latents") or {})]
        bces = [p["bce"] for p in parts if p["bce_frames"]]
        weights = [p["bce_frames"] for p in parts if p["bce_frames"]]
        kl = np.asarray([p["kl_per_dim"] for p in parts if p["n"]], np.float64)
        n = np.asarray([p["n"] for p in parts if p["n"]], np.float64)
        out[name] = {
            "episodes": len(parts),
            "n": int(sum(p["n"] for p in parts)),
            "n_nonfinite": int(sum(p["n_nonfinite"] for p in parts)),
            "kl_mean": float(np.average(kl.sum(axis=1), weights=n)) if n.size else float("nan"),
            "kl_per_dim": np.average(kl, axis=0, weights=n).tolist() if n.size else [],
            "bce": float(np.average(bces, weights=weights)) if bces else float("nan"),
            "bce_frames": int(sum(weights)),
            "active_dims": _pooled_active(parts),
        }
    return out


def _pooled_active(parts: list[dict[str, Any]]) -> int:
    points = [row for p in parts for row in p.get("points", [])]
    if len(points) < 2:
        return 0
    m = np.asarray(points, np.float64)
    return int(latent_statistics(m, np.zeros_like(m))["active_dims"])


def episode_entry(result: dict[str, Any]) -> dict[str, Any]:
    """An episode's entry for metrics.json: everything but the bulky affordance rows."""
    out = {k: v for k, v in result.items() if k not in ("affordance", "slot_points")}
    if result.get("affordance"):
        a = result["affordance"]
        out["affordance"] = affordance_scores(a)
        out["affordance"]["unmatched_slots"] = a["unmatched_slots"]
    if result.get("latents"):
        out["latents"] = {
            n: {k: v for k, v in s.items() if k != "points"} for n, s in result["latents"].items()
        }
    return out


def episode_facts(result: dict[str, Any]) -> dict[str, Any]:
    """The identity facts of an evaluated episode: task, policy, encoder and its task config.

    The config is read from the episode file's metadata (a damaged file: none).
    """
    from analysis.errors import AnalysisError
    from analysis.replay import open_episode

    ep = result["episode"]
    facts = {k: ep.get(k) for k in ("task", "policy", "encoder")}
    try:
        with open_episode(result["path"], verify="chunks") as opened:
            facts["config"] = dict(opened.info.config)
    except (RecorderError, AnalysisError, OSError):
        pass
    return facts


def _outcomes(eps: list[dict[str, Any]]) -> tuple[list[bool], list[float]]:
    """(successes, rewards) of a run's evaluated episodes."""
    return [e["episode"]["success"] for e in eps], [e["episode"]["reward"] for e in eps]


def run_metrics(run: RunResults, *, val_fraction: float | None = None) -> dict[str, Any]:
    """Aggregated figures of one run (one agent / seed), with its identity (`config_identity`).

    `agent_seed` is the manifest config's agent seed (None when it records none): compare
    pairs two groups' runs by it.
    """
    eps = run.episodes
    manifest = run.manifest or {}
    config = manifest.get("config") if isinstance(manifest.get("config"), dict) else {}
    first = eps[0]["episode"] if eps else {}
    keys = sorted({k for e in eps for k, v in e["episode"].items() if isinstance(v, int | float)})
    keys = [
        k for k in keys if k not in ("seed", "episode_index") and not isinstance(first.get(k), bool)
    ]
    return {
        "path": str(run.path),
        "task": first.get("task"),
        "policy": first.get("policy"),
        "encoder": first.get("encoder"),
        "code_version": manifest.get("code_version"),
        "identity": config_identity(manifest.get("config"), episode_facts(eps[0]) if eps else None),
        "agent_seed": config.get("agent_seed"),
        "episode_paths": [e["path"] for e in eps],
        "damaged": [{"path": p, "error": err} for p, err in run.damaged],
        "incomplete": list(run.incomplete),
        "policy_summary": policy_summary(
            *_outcomes(eps), reward_range=reward_bounds([first.get("task")])
        ),
        "episode": {k: _numeric_summary([e["episode"].get(k) for e in eps]) for k in keys},
        "segmentation": _pooled_segmentation(eps),
        "affordance": _affordance(eps, val_fraction),
        "latents": _latents(eps),
    }


def group_key(run: dict[str, Any]) -> str:
    """A group's label: task, policy and encoder (groups of one label may differ in config)."""
    return f"{run['task']}|{run['policy']}|{run['encoder'] or '-'}"


def run_groups(
    per_run: list[dict[str, Any]],
    outcomes: dict[str, tuple[list[bool], list[float]]] | None = None,
) -> list[dict[str, Any]]:
    """Runs whose identities are equal (configs equal but for seeds), one group each.

    Args:
        per_run: `run_metrics` of every run.
        outcomes: Run path -> (successes, rewards) of its episodes, for intervals clustered
            at the agent seed over episodes; None (or a run missing): from the summaries.

    Returns:
        In order of first run: `group` (1, 2, ...), `key` (`group_key`), `identity`, `runs`
        (paths), `differs_in` (`config_difference` from group 1; empty for group 1 itself)
        and `seed_table`'s figures over the runs (one run = one agent seed).
    """
    groups: list[tuple[dict[str, Any], list[dict[str, Any]]]] = []
    for r in per_run:
        if r["task"] is None:
            continue
        identity = r.get("identity") or {}
        for gid, rs in groups:
            if gid == identity:
                rs.append(r)
                break
        else:
            groups.append((identity, [r]))
    first = groups[0][0] if groups else {}
    return [
        {
            "group": i,
            "key": group_key(rs[0]),
            "identity": identity,
            "runs": [r["path"] for r in rs],
            "differs_in": config_difference(first, identity) if i > 1 else [],
            **_seed_table(rs, outcomes),
        }
        for i, (identity, rs) in enumerate(groups, start=1)
    ]


def _seed_table(
    runs: list[dict[str, Any]], outcomes: dict[str, tuple[list[bool], list[float]]] | None
) -> dict[str, Any]:
    """`seed_table` of a group's runs, over their episodes when every run's are known."""
    known = outcomes is not None and all(r["path"] in outcomes for r in runs)
    return seed_table(
        [r["policy_summary"] for r in runs],
        outcomes=[outcomes[r["path"]] for r in runs] if known and outcomes else None,
        reward_range=reward_bounds(r["task"] for r in runs),
    )


def build_metrics(
    runs: list[RunResults],
    *,
    val_fraction: float | None = None,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The whole `metrics.json` document for a set of runs."""
    per_run = [run_metrics(r, val_fraction=val_fraction) for r in runs]
    return {
        "format": METRICS_FORMAT,
        "version": METRICS_VERSION,
        "options": options or {},
        "runs": per_run,
        "groups": run_groups(per_run, {str(r.path): _outcomes(r.episodes) for r in runs}),
        "episodes": [dict(episode_entry(e), run=str(r.path)) for r in runs for e in r.episodes],
    }


def flat_metrics(entry: dict[str, Any]) -> dict[str, float | bool | None]:
    """Scalar figures of one metrics.json episode entry, keyed `section/name` (for regress)."""
    out: dict[str, float | bool | None] = {}
    for k, v in entry["episode"].items():
        if isinstance(v, bool | int | float) or v is None:
            out[f"episode/{k}"] = v
    seg = entry.get("segmentation")
    if seg:
        for k in (*SEG_KEYS, "split_mean", "merged_mean", "frames"):
            out[f"segmentation/{k}"] = seg.get(k)
        for k in MERGE_KEYS:
            if k in seg:
                out[f"segmentation/{k}"] = seg[k]
    aff = entry.get("affordance")
    if aff:
        for k in ("macro_precision", "macro_recall", "macro_f1", "macro_accuracy", "n"):
            out[f"affordance/{k}"] = aff.get(k)
    for name, lat in (entry.get("latents") or {}).items():
        for k in ("kl_mean", "bce", "active_dims", "n", "n_nonfinite"):
            out[f"latent/{name}/{k}"] = lat.get(k)
    return out
