"""Paired comparisons between rows of a study table evaluated on the same scene seeds.

A row is {seed index: [episode, ...]}, each episode a dict with its scene `seed`, a boolean
`success` and the row's value figure (bc-pour: `reward`; latent-control: `final_distance`).
Episodes pair by (seed index, scene seed); a row with a single seed (a deterministic
expert) pairs with every seed of the other. Success is compared by exact McNemar, the
value by a paired t interval (`analysis.compare_stats`), Holm-adjusted within the pair.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from analysis.compare_stats import judge, paired_success, paired_values

Row = Mapping[int, Sequence[Mapping[str, Any]]]


def align(a: Row, b: Row, value: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(success A, success B, value A, value B) over the shared (seed index, scene seed)
    pairs; None with fewer than 2 pairs."""
    xs: list[tuple[bool, bool, float, float]] = []
    for s in sorted(set(a) | set(b)):
        ea = a.get(s, a.get(0) if len(a) == 1 else None)
        eb = b.get(s, b.get(0) if len(b) == 1 else None)
        if not ea or not eb:
            continue
        by_seed = {e["seed"]: e for e in eb}
        xs += [(x["success"], by_seed[x["seed"]]["success"], x[value], by_seed[x["seed"]][value])
               for x in ea if x["seed"] in by_seed]
    if len(xs) < 2:
        return None
    arr = np.array(xs, dtype=float)
    return arr[:, 0] > 0, arr[:, 1] > 0, arr[:, 2], arr[:, 3]


def compare_rows(a: Row, b: Row, *, value: str, better: int) -> list[dict[str, Any]]:
    """Success and `value` of B against A (difference = B - A) as report rows with their
    verdicts; `better` = +1 when a higher value is better, -1 when lower is. Empty when the
    rows share fewer than 2 scenes."""
    pair = align(a, b, value)
    if pair is None:
        return []
    sa, sb, va, vb = pair
    s, v = paired_success(sa, sb), paired_values(va, vb, value)
    s.better, v.better = 1, better
    return [{"figure": c.figure, "n": c.n, "mean_a": c.a, "mean_b": c.b, "diff": c.diff, "low": c.low,
             "high": c.high, "p": c.p, "p_holm": c.p_holm, "test": c.test, "verdict": c.verdict}
            for c in judge([s, v])]


RESOLVED_VERDICTS = ("IMPROVED", "REGRESSED", "CHANGED")
"""Verdicts of a test significant after Holm (`analysis.compare_stats.judge`)."""


def resolved(row: Mapping[str, Any]) -> bool:
    """Whether a comparison row's difference is resolved: its 95% interval excludes 0 and its
    test is significant after Holm. At the margin the two can disagree (an interval just
    clear of 0 beside an exact McNemar p of 0.055); such a row is not called resolved."""
    return bool((row["low"] > 0 or row["high"] < 0) and row["verdict"] in RESOLVED_VERDICTS)
