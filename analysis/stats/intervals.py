"""Interval arithmetic on top-level clusters: cluster-robust SE, t and logit-t intervals,
and the cluster bootstrap (percentile, BCa, optionally nested).

Every function here takes per-cluster sums: cluster c holds `counts[c]` units whose values
sum to `sums[c]`; the estimate is the pooled mean sum(sums) / sum(counts).

Bootstrap choice: by default only the top level is resampled (clusters drawn with
replacement, each taken whole). That is the standard conservative choice: the spread of
top-cluster totals already carries every lower level's variance, while resampling the
lower levels as well counts their variance twice (Davison & Hinkley 1997, sec. 3.8;
Field & Welsh 2007). `nested_draws` resamples further levels for callers who want it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

Leaf = tuple[float, float]
Node = Leaf | list["Node"]


def pooled_se(sums: np.ndarray, counts: np.ndarray) -> tuple[float, float]:
    """The pooled mean and its cluster-robust (CR1) standard error.

    Args:
        sums: (G,) per-cluster sums of unit values.
        counts: (G,) per-cluster unit counts (all > 0).

    Returns:
        (estimate, se): se = sqrt(G / (G - 1) * sum_c (sums_c - counts_c * estimate)^2) / N,
        the linearised ratio-estimator SE, equal to statsmodels' OLS `cov_type="cluster"` SE
        and, with equal cluster sizes, to the SE of the mean of cluster means. se is NaN
        with fewer than 2 clusters; both are NaN with none.
    """
    total = float(counts.sum())
    if total == 0:
        return math.nan, math.nan
    est = float(sums.sum()) / total
    g = int(sums.size)
    if g < 2:
        return est, math.nan
    resid = sums - counts * est
    return est, math.sqrt(g / (g - 1) * float(np.sum(resid * resid))) / total


def t_interval(est: float, se: float, df: float, confidence: float) -> tuple[float, float]:
    """est -/+ t_{df, (1 + confidence) / 2} * se; NaN when se or df is not usable."""
    if not (math.isfinite(se) and math.isfinite(df) and df > 0):
        return math.nan, math.nan
    half = float(stats.t.ppf(0.5 + confidence / 2, df)) * se
    return est - half, est + half


def t_p(est: float, se: float, df: float, *, null: float = 0.0) -> float:
    """Two-sided t p of `est` against `null`; with se = 0, 1 if est == null else 0."""
    if not (math.isfinite(se) and math.isfinite(df) and df > 0 and math.isfinite(est)):
        return math.nan
    if se == 0:
        return 1.0 if est == null else 0.0
    return float(2 * stats.t.sf(abs(est - null) / se, df))


def logit_t_interval(
    est: float, se: float, df: float, confidence: float, bounds: tuple[float, float]
) -> tuple[float, float]:
    """A t interval on the logit of (est - lo) / (hi - lo), mapped back: inside the bounds.

    The SE moves to the logit scale by the delta method, se / ((hi - lo) p (1 - p)). An
    estimate on a bound has no logit; `at_bound_interval` covers that case.
    """
    lo, hi = bounds
    p = (est - lo) / (hi - lo)
    if not 0 < p < 1:
        return math.nan, math.nan
    eta = math.log(p / (1 - p))
    low, high = t_interval(eta, se / ((hi - lo) * p * (1 - p)), df, confidence)
    if not math.isfinite(low):
        return math.nan, math.nan
    return lo + (hi - lo) * _expit(low), lo + (hi - lo) * _expit(high)


def _expit(x: float) -> float:
    return 1 / (1 + math.exp(-x)) if x >= 0 else math.exp(x) / (1 + math.exp(x))


def at_bound_interval(
    est: float, bounds: tuple[float, float], n_clusters: int, confidence: float
) -> tuple[float, float] | None:
    """The interval of an estimate sitting on a bound (every value there), else None.

    No method can see spread then; the interval runs from that bound to the exact
    Clopper–Pearson bound of 0 successes in `n_clusters` trials, 1 - (alpha/2)^(1/G), of the
    range: each cluster counted as one trial, which is conservative.
    """
    lo, hi = bounds
    if n_clusters < 2 or est not in (lo, hi):
        return None
    reach = (hi - lo) * (1 - ((1 - confidence) / 2) ** (1 / n_clusters))
    return (lo, lo + reach) if est == lo else (hi - reach, hi)


def ratio_draws(
    sums: np.ndarray, counts: np.ndarray, rng: np.random.Generator, n_boot: int
) -> np.ndarray:
    """(n_boot,) pooled means of top clusters resampled with replacement, each taken whole."""
    g = int(sums.size)
    pick = rng.integers(0, g, size=(n_boot, g))  # (B, G)
    return sums[pick].sum(axis=1) / counts[pick].sum(axis=1)


def _tree(values: np.ndarray, paths: np.ndarray, idx: np.ndarray, depth: int, stages: int) -> Node:
    if depth == stages:
        return float(values[idx].sum()), float(idx.size)
    col = paths[idx, depth]
    order = np.argsort(col, kind="stable")
    idx, col = idx[order], col[order]
    cuts = np.flatnonzero(np.diff(col)) + 1
    return [_tree(values, paths, part, depth + 1, stages) for part in np.split(idx, cuts)]


def _draw(rng: np.random.Generator, node: Node) -> Leaf:
    if isinstance(node, tuple):
        return node
    s = n = 0.0
    for k in rng.integers(0, len(node), size=len(node)):
        ds, dn = _draw(rng, node[k])
        s, n = s + ds, n + dn
    return s, n


def nested_draws(
    values: np.ndarray, paths: np.ndarray, stages: int, rng: np.random.Generator, n_boot: int
) -> np.ndarray:
    """(n_boot,) pooled means of a multi-stage bootstrap.

    Args:
        values: (U,) unit values.
        paths: (U, D) level codes of each unit, top level first.
        stages: How many levels are resampled, from the top (1: top clusters only).
        rng: The random generator.
        n_boot: Number of draws.
    """
    root = _tree(values, paths, np.arange(values.size), 0, stages)
    out = np.empty(n_boot)
    for b in range(n_boot):
        s, n = _draw(rng, root)
        out[b] = s / n
    return out


def jackknife_ratio(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(G,) pooled means leaving out one top cluster at a time."""
    return (sums.sum() - sums) / (counts.sum() - counts)


def bca_params(draws: np.ndarray, est: float, jackknife: np.ndarray) -> tuple[float, float]:
    """(z0, acceleration) of Efron's BCa interval.

    Args:
        draws: (B,) bootstrap draws.
        est: The estimate on the data.
        jackknife: (J,) leave-one-cluster-out estimates (for the acceleration).
    """
    b = draws.size
    share = (np.sum(draws < est) + 0.5 * np.sum(draws == est)) / b
    z0 = float(stats.norm.ppf(min(max(share, 0.5 / b), 1 - 0.5 / b)))
    dev = jackknife.mean() - jackknife
    denom = float(np.sum(dev**2)) ** 1.5
    accel = float(np.sum(dev**3)) / (6 * denom) if denom > 0 else 0.0
    return z0, accel


def bootstrap_interval(
    draws: np.ndarray, confidence: float, bca: tuple[float, float] | None = None
) -> tuple[float, float]:
    """The percentile interval of `draws`, or the BCa one given (z0, acceleration)."""
    if draws.size == 0:
        return math.nan, math.nan
    alpha = 1 - confidence
    q = np.array([alpha / 2, 1 - alpha / 2])
    if bca is not None:
        z0, accel = bca
        z = z0 + stats.norm.ppf(q)
        q = stats.norm.cdf(z0 + z / (1 - accel * z))
    low, high = np.quantile(draws, q)
    return float(low), float(high)


def bootstrap_p(draws: np.ndarray, null: float = 0.0) -> float:
    """Two-sided p from inverting the percentile interval at `null` (for estimates)."""
    if draws.size == 0:
        return math.nan
    below = (np.sum(draws < null) + 0.5 * np.sum(draws == null)) / draws.size
    return float(min(1.0, 2 * min(below, 1 - below)))
