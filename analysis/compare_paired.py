"""`rolldeck compare`'s per-episode tests: episodes of A and B paired by (task, scene seed).

Each side's metrics document lists its episodes with their outcome and per-episode
figures; where both sides hold each (task, seed) once, the episodes they share are paired
and compared with `compare_stats`' paired tests; otherwise every episode is used unpaired
and the table says why: a side has no episodes, a side holds a (task, scene seed) twice, or
the sides share none (another task, or other scene seeds).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from analysis.compare_stats import (
    Comparison,
    judge,
    paired_success,
    paired_values,
    unpaired_success,
    unpaired_values,
)
from analysis.stats.identity import printable

BETTER: dict[str, int] = {
    "reward": 1,
    "success_rate": 1,
    "extra/spheres_in_target": 1,
    "extra/spheres_spilled": -1,
    "extra/final_distance": -1,
    "time_to_first_sphere_s": -1,
    "action_speed_rms": -1,
    "action_accel_rms": -1,
    "action_jerk_rms": -1,
    "segmentation/fg_ari": 1,
    "segmentation/object_fg_ari": 1,
    "segmentation/miou": 1,
}
"""Figures whose better direction is known (+1 higher, -1 lower); others are only CHANGED."""
NOT_OUTCOMES = frozenset({"seed", "episode_index", "n_objects", "n_spheres", "duration_s", "length"})
"""Per-episode numbers that describe the setting, not how the policy did."""


def _numbers(e: dict[str, Any]) -> dict[str, float] | None:
    """One metrics-document episode's outcome numbers (None unless it was evaluated)."""
    if e.get("status") != "ok" or not isinstance(e.get("episode"), dict):
        return None
    ep = e["episode"]
    values = {k: float(v) for k, v in ep.items() if isinstance(v, int | float) and not isinstance(v, bool)
              and k not in NOT_OUTCOMES}  # fmt: skip
    values["success_rate"] = float(bool(ep.get("success")))
    for k, v in (e.get("segmentation") or {}).items():
        if isinstance(v, int | float) and not isinstance(v, bool) and not k.endswith("frames"):
            values[f"segmentation/{k}"] = float(v)
    return values


def _keys(doc: dict[str, Any]) -> list[tuple[str, int]]:
    """(task, scene seed) of every evaluated episode of a side, in order (repeats kept)."""
    return [(str(e["episode"].get("task")), int(e["episode"].get("seed", -1)))
            for e in doc.get("episodes", []) if _numbers(e) is not None]  # fmt: skip


def _episodes(doc: dict[str, Any]) -> dict[tuple[str, int], dict[str, float]] | None:
    """(task, seed) -> that episode's numbers; None if a (task, seed) occurs twice."""
    out: dict[tuple[str, int], dict[str, float]] = {}
    for e in doc.get("episodes", []):
        values = _numbers(e)
        if values is None:
            continue
        key = (str(e["episode"].get("task")), int(e["episode"].get("seed", -1)))
        if key in out:
            return None
        out[key] = values
    return out


def _flat(doc: dict[str, Any]) -> list[dict[str, float]]:
    return [v for v in map(_numbers, doc.get("episodes", [])) if v is not None]


def seed_ranges(seeds: list[int]) -> str:
    """Scene seeds as ranges: [0, 1, 2, 5] -> "0-2, 5" (the first 4 ranges, then "...")."""
    runs: list[list[int]] = []
    for s in sorted(set(seeds)):
        if runs and runs[-1][1] == s - 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    parts = [str(lo) if lo == hi else f"{lo}-{hi}" for lo, hi in runs]
    return ", ".join(parts[:4]) + (", ..." if len(parts) > 4 else "")


def unpaired_reason(a: dict[str, Any], b: dict[str, Any]) -> tuple[str, str]:
    """Why the episodes of A and B cannot be paired by (task, scene seed): (reason, detail)."""
    ka, kb = _keys(a), _keys(b)
    if not ka or not kb:
        return "a side has no episodes", ""
    for side, keys in (("A", ka), ("B", kb)):
        counts = Counter(keys)
        twice = sorted(k for k, n in counts.items() if n > 1)
        if twice:
            (task, seed), more = twice[0], f" (and {len(twice) - 1} more seeds)" if len(twice) > 1 else ""
            return "a side holds a scene seed twice", f"{side} has {printable(task)} seed {seed} {counts[twice[0]]} times{more}"
    ta, tb = {t for t, _ in ka}, {t for t, _ in kb}
    if not ta & tb:
        return "the sides share no task", f"A is {printable('+'.join(sorted(ta)))}, B is {printable('+'.join(sorted(tb)))}"
    sa = seed_ranges([s for t, s in ka if t in tb])
    sb = seed_ranges([s for t, s in kb if t in ta])
    return "the sides share no scene seed", f"A has seeds {sa}, B has seeds {sb}"


def episode_tests(a: dict[str, Any], b: dict[str, Any]) -> tuple[list[Comparison], dict[str, Any]]:
    """Every per-episode figure of A against B, judged; plus how the episodes were matched."""
    ea, eb = _episodes(a), _episodes(b)
    rows: list[Comparison] = []
    if ea is not None and eb is not None and set(ea) & set(eb):
        keys = sorted(set(ea) & set(eb))
        how = {"paired": True, "pairs": len(keys), "only_a": len(set(ea) - set(eb)), "only_b": len(set(eb) - set(ea))}
        names = sorted(set.intersection(*(set(ea[k]) & set(eb[k]) for k in keys)))
        for name in names:
            xa = np.array([ea[k][name] for k in keys])
            xb = np.array([eb[k][name] for k in keys])
            ok = np.isfinite(xa) & np.isfinite(xb)
            if ok.sum() == 0:
                continue
            test = paired_success if name == "success_rate" else paired_values
            rows.append(test(xa[ok], xb[ok], name))
    else:
        fa, fb = _flat(a), _flat(b)
        why, detail = unpaired_reason(a, b)
        how = {"paired": False, "a": len(fa), "b": len(fb), "why": why, "detail": detail}
        if fa and fb:
            for name in sorted(set.intersection(*(set(r) for r in fa + fb))):
                xa = np.array([r[name] for r in fa])
                xb = np.array([r[name] for r in fb])
                xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
                if len(xa) and len(xb):
                    test = unpaired_success if name == "success_rate" else unpaired_values
                    rows.append(test(xa, xb, name))
    for row in rows:
        row.better = BETTER.get(row.figure, 0)
    return judge(rows), how


def verdict_table(rows: list[Comparison], how: dict[str, Any]) -> list[str]:
    """The tests as text lines."""
    if how["paired"]:
        head = (f"per episode, paired by scene seed: {how['pairs']} pair(s)"
                + (f" ({how['only_a']} only in A, {how['only_b']} only in B, not used)" if how["only_a"] or how["only_b"]
                   else ""))  # fmt: skip
    else:
        head = f"per episode, UNPAIRED ({how['why']}): {how.get('a', 0)} vs {how.get('b', 0)} episode(s)"
        head += f"; {how['detail']}" if how.get("detail") else ""
    if not rows:
        return [head, "  (no per-episode figure on both sides)"]
    width = max(len(printable(r.figure)) for r in rows)
    lines = [head, f"  {'figure':<{width}}  {'A':>9}  {'B':>9}  {'B - A':>9}  {'95% interval':>21}  "
                   f"{'p (Holm)':>9}  {'MDD':>8}  verdict      test"]  # fmt: skip
    for r in rows:
        interval = f"[{_g(r.low)}, {_g(r.high)}]"
        lines.append(f"  {printable(r.figure):<{width}}  {_g(r.a):>9}  {_g(r.b):>9}  {_g(r.diff):>9}  {interval:>21}  "
                     f"{_g(r.p_holm):>9}  {_g(r.mdd):>8}  {r.verdict:<12} {r.test}")  # fmt: skip
    return lines


def _g(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4g}"
