"""Table 23's metrics with intervals and tests clustered by test episode.

Design (`DESIGN`): the unit of analysis is the Algorithm-3 item (one slot of one frame:
the acted-on object's slot, or a free slot as a negative); items of one test episode are one
cluster, never independent: every interval and test works on whole episodes. Head seeds are
a second random level, crossed with the episodes (every head is scored on every test
episode): a row's figure is the mean over its heads, its ± the standard deviation over
heads, its interval over episodes with the heads held fixed. One encoder seed per row: the
encoder's seed-to-seed spread is not measured.

Macro recall, precision and F1 are not means of per-item values, so `estimate_mean` does not
apply; accuracy (the share of right item x affordance decisions) is, and is treated the same
way so that all four share one machinery. Each is a smooth function of per-episode confusion
counts (TP, FP, FN, TN per affordance and head), the only per-episode data kept:

* the standard error: each per-affordance ratio (F1 = 2 TP / (2 TP + FP + FN), recall,
  precision, accuracy) linearised around its pooled value; the cluster-robust (CR1) SE is
  sqrt(G / (G - 1) * sum of squared per-episode influences) (for accuracy exactly the
  stats layer's `pooled_se` of the items clustered by episode);
* the interval, by `method`: "cluster_t" (the default, as the stats layer's): t on G - 1 df
  around that SE, for a row on the logit scale inside [0, 1]; or "percentile": the cluster
  bootstrap, whole test episodes drawn with replacement (one set of `N_BOOT` draws per
  split, shared by every row, so a paired difference resamples the same episodes for both
  rows) and the metric recomputed per draw. The layer's bench finds that bootstrap
  under-covering below about 30 clusters (0.90-0.92 with 12), and with 2 episodes it has 3
  possible resamples; the full preset has 12 and 20 test episodes, so the t interval is the
  default and the bootstrap interval is shown beside it as a cross-check;
* the p of a paired difference: the t p ("cluster_t") or, for "percentile", the swap test:
  the two rows' outcomes swapped within whole episodes, exact over all 2^G swaps up to
  `analysis.stats.differences.EXACT_FLIPS` episodes, Monte Carlo beyond (the cluster
  sign-flip test's analogue for a metric that is not a mean); the swap p is always in
  `p_permutation`. `analysis.stats.judge` uses the SE with t on G - 1 df either way.

Results are the statistics layer's `Estimate` and `Difference`.
"""

from __future__ import annotations

import math

import numpy as np

from analysis.stats import Design, Difference, Estimate
from analysis.stats import intervals as iv
from analysis.stats.differences import EXACT_FLIPS

METRICS: tuple[str, ...] = ("recall", "precision", "f1", "accuracy")
"""Table 23's columns: macro recall, precision, F1 over the affordances, and accuracy."""
DESIGN = Design(levels=("episode", "item"), unit="item", paired_on="episode")
"""Items within test episodes; clustered (and two rows paired) on the test episode."""
N_BOOT = 10_000
"""Bootstrap draws (enough for Holm's widened intervals in a family of some 30 tests)."""
N_PERM = 20_000
"""Monte Carlo swaps with more than EXACT_FLIPS episodes."""
CONFIDENCE = 0.95
METHOD = "cluster_t"
"""The default interval method (see the module doc)."""
METHODS = ("cluster_t", "percentile")


def episode_counts(targets: np.ndarray, decisions: np.ndarray, episode: np.ndarray, n_episodes: int) -> np.ndarray:
    """(G, L, 4) TP, FP, FN, TN per episode and affordance.

    Args:
        targets: (N, L) 0/1 true affordances of the items.
        decisions: (N, L) 0/1 decisions of one head.
        episode: (N,) each item's episode, 0..G-1.
        n_episodes: G.
    """
    t, d = np.asarray(targets, bool), np.asarray(decisions, bool)
    out = np.zeros((n_episodes, t.shape[1], 4))
    for k, hit in enumerate((t & d, ~t & d, t & ~d, ~t & ~d)):
        np.add.at(out[:, :, k], np.asarray(episode, np.int64), hit.astype(np.float64))
    return out


def _ratio(totals: np.ndarray, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) (..., L) of the per-affordance ratio of (..., L, 4) counts."""
    tp, fp, fn, tn = (totals[..., k] for k in range(4))
    if metric == "recall":
        return tp, tp + fn
    if metric == "precision":
        return tp, tp + fp
    if metric == "f1":
        return 2 * tp, 2 * tp + fp + fn
    if metric == "accuracy":
        return tp + tn, tp + fp + fn + tn
    raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")


def macro(totals: np.ndarray, metric: str) -> np.ndarray:
    """(...) the metric of (..., L, 4) summed counts: the mean over affordances of each
    ratio, 0 where its denominator is 0 (scikit-learn's zero_division=0)."""
    num, den = _ratio(totals, metric)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0).mean(axis=-1)


def row_value(counts: np.ndarray, metric: str) -> float:
    """A row's figure: the mean over heads of the metric on all its test items.

    Args:
        counts: (S, G, L, 4) per head, episode and affordance.
        metric: One of METRICS.
    """
    return float(macro(counts.sum(axis=1), metric).mean())


def influence(counts: np.ndarray, metric: str) -> np.ndarray:
    """(G,) each episode's linearised influence on `row_value` (they sum to 0)."""
    num, den = _ratio(counts, metric)  # (S, G, L)
    num_t, den_t = num.sum(axis=1, keepdims=True), den.sum(axis=1, keepdims=True)
    ratio = np.divide(num_t, den_t, out=np.zeros_like(num_t), where=den_t > 0)
    per = np.divide(num - ratio * den, den_t, out=np.zeros_like(num), where=den_t > 0)
    return per.mean(axis=(0, 2))


def cluster_se(u: np.ndarray) -> float:
    """CR1 SE from (G,) influences: sqrt(G / (G - 1) * sum u^2); NaN with fewer than 2."""
    g = int(u.size)
    return math.sqrt(g / (g - 1) * float(np.sum(u * u))) if g >= 2 else math.nan


def resample_weights(n_episodes: int, *, n_boot: int = N_BOOT, seed: int = 0) -> np.ndarray:
    """(B, G) how often each episode is drawn in each bootstrap resample.

    Draw b takes `rng.integers(0, G, size=(B, G))[b]` (rng = numpy's default_rng(seed)).
    """
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, n_episodes, size=(n_boot, n_episodes))
    out = np.zeros((n_boot, n_episodes))
    np.add.at(out, (np.arange(n_boot)[:, None], picks), 1.0)
    return out


def draws(counts: np.ndarray, metric: str, weights: np.ndarray) -> np.ndarray:
    """(B,) the row's figure on each resample of episodes."""
    totals = np.einsum("bg,sglk->bslk", weights, counts)
    return macro(totals, metric).mean(axis=1)


def swap_p(first: np.ndarray, second: np.ndarray, metric: str, *, n_perm: int = N_PERM, seed: int = 0) -> float:
    """Two-sided p of two rows' outcomes swapped within whole episodes (see the module doc).

    Args:
        first: (S, G, L, 4) counts of one row.
        second: The other row's, the same shape (the same heads' seeds, the same episodes).
        metric: One of METRICS.
        n_perm: Monte Carlo swaps (more than EXACT_FLIPS episodes).
        seed: Seeds the Monte Carlo swaps.

    Returns:
        The share of swap patterns whose |difference| reaches the observed one (exact: all
        2^G, the observed one among them; Monte Carlo: (1 + hits) / (1 + n_perm)); NaN with
        fewer than 2 episodes.
    """
    g = first.shape[1]
    if g < 2:
        return math.nan
    shape = (first.shape[0], first.shape[2], 4)
    a_tot, b_tot = first.sum(axis=1).reshape(-1), second.sum(axis=1).reshape(-1)
    delta = (second - first).transpose(1, 0, 2, 3).reshape(g, -1)  # (G, S*L*4): what a swap moves
    observed = abs(row_value(first, metric) - row_value(second, metric))
    exact = g <= EXACT_FLIPS
    total = 2**g if exact else n_perm
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, total, 8192):
        if exact:
            idx = np.arange(start, min(start + 8192, total))
            bits = ((idx[:, None] >> np.arange(g)[None, :]) & 1).astype(np.float64)  # (F, G)
        else:
            bits = rng.integers(0, 2, size=(min(8192, total - start), g)).astype(np.float64)
        moved = bits @ delta
        a = macro((a_tot + moved).reshape(-1, *shape), metric).mean(axis=1)
        b = macro((b_tot - moved).reshape(-1, *shape), metric).mean(axis=1)
        hits += int(np.sum(np.abs(a - b) >= observed - 1e-12 * max(1.0, observed)))
    return hits / total if exact else (1 + hits) / (1 + n_perm)


def _check(method: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def _note(g: int, se: float) -> str:
    return "fewer than 2 clusters" if g < 2 else "no spread between clusters" if se == 0 else ""


def row_estimate(counts: np.ndarray, metric: str, weights: np.ndarray | None = None, *, n_items: int,
                 method: str = METHOD, confidence: float = CONFIDENCE) -> Estimate:
    """One row's figure with its interval over test episodes (heads held fixed).

    Args:
        counts: (S, G, L, 4) the row's counts.
        metric: One of METRICS.
        weights: (B, G) `resample_weights` of the split ("percentile" only).
        n_items: The row's test items (the units).
        method: "cluster_t" or "percentile" (see the module doc).
        confidence: The interval's coverage.
    """
    _check(method)
    g = counts.shape[1]
    est, se = row_value(counts, metric), cluster_se(influence(counts, metric))
    df = float(g - 1) if g >= 2 else math.nan
    low = high = math.nan
    bounds = (0.0, 1.0)
    if g >= 2 and method == "percentile":
        if weights is None:
            raise ValueError("method 'percentile' needs the split's resample weights")
        low, high = iv.bootstrap_interval(draws(counts, metric, weights), confidence)
    elif g >= 2:
        edge = iv.at_bound_interval(est, bounds, g, confidence)
        low, high = edge if edge is not None else (est, est) if se == 0 else iv.logit_t_interval(
            est, se, df, confidence, bounds)
    return Estimate(metric=metric, estimate=est, low=low, high=high, p=math.nan, se=se, df=df, n_clusters=g,
                    n_units=n_items, level=DESIGN.top, unit=DESIGN.unit, method=method, confidence=confidence,
                    bounds=bounds, note=_note(g, se))  # fmt: skip


def row_difference(first: np.ndarray, second: np.ndarray, metric: str, weights: np.ndarray | None = None, *,
                   compare: str, name: str, method: str = METHOD, confidence: float = CONFIDENCE,
                   seed: int = 0) -> Difference:
    """first - second on one metric, paired on the test episode (see the module doc).

    Args:
        first: (S, G, L, 4) counts of the first row.
        second: The second row's (the same heads' seeds and episodes).
        metric: One of METRICS.
        weights: (B, G) the split's `resample_weights` (the same draws for both rows;
            "percentile" only).
        compare: "a - b".
        name: The test's metric name in its family ("video/f1").
        method: "cluster_t" or "percentile".
        confidence: The interval's coverage.
        seed: Seeds the Monte Carlo swaps.
    """
    _check(method)
    g = first.shape[1]
    mean_a, mean_b = row_value(first, metric), row_value(second, metric)
    est = mean_a - mean_b
    se = cluster_se(influence(first, metric) - influence(second, metric))
    df = float(g - 1) if g >= 2 else math.nan
    low = high = p = p_swap = math.nan
    boot = None
    if g >= 2:
        p_swap = swap_p(first, second, metric, seed=seed)
        if method == "percentile":
            if weights is None:
                raise ValueError("method 'percentile' needs the split's resample weights")
            boot = draws(first, metric, weights) - draws(second, metric, weights)
            (low, high), p = iv.bootstrap_interval(boot, confidence), p_swap
        else:
            (low, high) = (est, est) if se == 0 else iv.t_interval(est, se, df, confidence)
            p = iv.t_p(est, se, df)
    return Difference(compare=compare, metric=name, estimate=est, low=low, high=high, p=p, se=se, df=df,
                      n_clusters=g, n_units=g, level=DESIGN.top, unit=str(DESIGN.paired_on), method=method,
                      confidence=confidence, paired=True, mean_first=mean_a, mean_second=mean_b,
                      p_permutation=p_swap, note=_note(g, se), draws=boot)  # fmt: skip


def bootstrap_difference(first: np.ndarray, second: np.ndarray | None, metric: str, weights: np.ndarray,
                         confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The percentile interval over resampled episodes of a row's figure (`second` None) or of
    first - second (both rows on the same draws); NaN with fewer than 2 episodes."""
    if first.shape[1] < 2:
        return math.nan, math.nan
    boot = draws(first, metric, weights)
    if second is not None:
        boot = boot - draws(second, metric, weights)
    return iv.bootstrap_interval(boot, confidence)


__all__ = ["CONFIDENCE", "DESIGN", "METHOD", "METRICS", "N_BOOT", "bootstrap_difference", "cluster_se", "draws", "episode_counts", "influence",
           "macro", "resample_weights", "row_difference", "row_estimate", "row_value", "swap_p"]
