"""Differences of means between two arms, paired within top clusters or unpaired.

Paired (`paired_difference`): both arms ran in the same top clusters (the same scene seeds,
or agent seeds matched by seed) and within each cluster their observations match on
`design.paired_on` (scene seed). Each matched key gives one difference (first - second),
each arm's value being the mean of its units under that key; the difference's interval and
tests then resample or sign-flip whole top clusters, so both arms' values of one cluster
always move together and the pairing stays inside the clustering. A pairing key seen in
only one arm is dropped (counted in `unmatched`). Scenes that every top cluster shares are
held fixed by this: conclusions are about those scenes. To generalise over scenes, make
"scene_seed" the top level.

Unpaired (`unpaired_difference`): the arms' top clusters are independent (each arm trained
its own encoder seeds). Welch's t on the two cluster-robust SEs (Satterthwaite df), the
bootstrap resampling each arm's clusters separately, and a cluster-label permutation test.
When the arms do share scenes but not top clusters, ignoring that is conservative.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from analysis.stats import intervals as iv
from analysis.stats.design import Design, Observations, codes, require_labels, to_units
from analysis.stats.errors import StatsError
from analysis.stats.estimate import check_options
from analysis.stats.results import Difference

EXACT_FLIPS = 16
"""With at most this many clusters the sign-flip test enumerates all 2^G sign vectors."""


def sign_flip_p(
    sums: np.ndarray, counts: np.ndarray, rng: np.random.Generator, n_perm: int
) -> float:
    """Two-sided p of the cluster sign-flip test of a paired mean difference of zero.

    Args:
        sums: (G,) per-cluster sums of paired differences.
        counts: (G,) pairs per cluster.
        rng: Generator for the Monte Carlo flips (more than `EXACT_FLIPS` clusters).
        n_perm: Monte Carlo flips.

    Returns:
        The share of sign vectors (all 2^G, or n_perm random ones plus the observed) whose
        |pooled mean| reaches the observed one; NaN with fewer than 2 clusters.
    """
    g = int(sums.size)
    if g < 2:
        return math.nan
    observed = abs(float(sums.sum()))
    tol = 1e-12 * max(1.0, float(np.abs(sums).sum()))
    if g <= EXACT_FLIPS:
        bits = (np.arange(2**g)[:, None] >> np.arange(g)[None, :]) & 1  # (2^G, G)
        stat = np.abs((1 - 2 * bits) @ sums)
        return float(np.mean(stat >= observed - tol))
    signs = rng.choice(np.array([-1.0, 1.0]), size=(n_perm, g))  # (n_perm, G)
    stat = np.abs(signs @ sums)
    return float((1 + np.sum(stat >= observed - tol)) / (1 + n_perm))


def permutation_p(
    first: tuple[np.ndarray, np.ndarray],
    second: tuple[np.ndarray, np.ndarray],
    rng: np.random.Generator,
    n_perm: int,
) -> float:
    """Two-sided p of permuting whole clusters between two independent arms.

    Args:
        first: (G1,) cluster sums and (G1,) unit counts of the first arm.
        second: The second arm's.
        rng: The generator.
        n_perm: Random permutations (the observed labelling is counted once more).
    """
    s = np.concatenate([first[0], second[0]])
    n = np.concatenate([first[1], second[1]])
    g1 = first[0].size
    if g1 < 1 or second[0].size < 1:
        return math.nan
    observed = abs(first[0].sum() / first[1].sum() - second[0].sum() / second[1].sum())
    pick = rng.random((n_perm, s.size)).argpartition(g1 - 1, axis=1)[:, :g1]  # (n_perm, G1)
    s1, n1 = s[pick].sum(axis=1), n[pick].sum(axis=1)
    stat = np.abs(s1 / n1 - (s.sum() - s1) / (n.sum() - n1))
    return float((1 + np.sum(stat >= observed - 1e-12 * max(1.0, observed))) / (1 + n_perm))


class _Pairs(NamedTuple):
    d: np.ndarray
    """(K,) first - second per matched pairing key."""
    paths: np.ndarray
    """(K, 2) each pair's top-cluster code and pair code."""
    mean_first: float
    mean_second: float
    unmatched: int


def _pairs(first: Observations, second: Observations, design: Design) -> _Pairs:
    """The matched pairs of the two arms (see the module doc)."""
    key = design.paired_on
    if key is None:
        raise StatsError("paired_difference needs design.paired_on (what pairs the arms)")
    levels = design.unit_levels
    keys = levels[: levels.index(key) + 1] if key in levels else (levels[0], key)
    for obs in (first, second):
        require_labels(obs, (*levels, *keys))
    keep = [np.isfinite(o.values) for o in (first, second)]
    arm = np.concatenate([np.zeros(keep[0].sum(), np.int64), np.ones(keep[1].sum(), np.int64)])
    col = {
        n: np.concatenate([o.labels[n][k] for o, k in zip((first, second), keep, strict=True)])
        for n in {*levels, *keys}
    }
    values = np.concatenate([o.values[k] for o, k in zip((first, second), keep, strict=True)])
    if values.size == 0:
        return _Pairs(np.zeros(0), np.zeros((0, 2), np.int64), math.nan, math.nan, 0)
    unit = codes([arm, *(col[n] for n in levels)])
    pair = codes([col[n] for n in keys])
    top = codes([col[levels[0]]])
    n_units = int(unit.max()) + 1
    unit_value = np.bincount(unit, values, n_units) / np.bincount(unit, minlength=n_units)
    unit_pair = np.full(n_units, -1)
    unit_pair[unit] = pair
    if np.any(unit_pair[unit] != pair):
        raise StatsError(
            f"{first.metric}: {key!r} varies within one {design.unit!r}; pair on a coarser label"
        )
    unit_arm = np.zeros(n_units, np.int64)
    unit_arm[unit] = arm
    n_pairs = int(pair.max()) + 1
    pair_top = np.zeros(n_pairs, np.int64)
    pair_top[pair] = top
    means = []
    for a in (0, 1):
        sel = unit_arm == a
        total = np.bincount(unit_pair[sel], unit_value[sel], n_pairs)
        count = np.bincount(unit_pair[sel], minlength=n_pairs)
        means.append(np.where(count > 0, total / np.maximum(count, 1), np.nan))
    both = np.isfinite(means[0]) & np.isfinite(means[1])
    unmatched = int(np.sum(np.isfinite(means[0]) ^ np.isfinite(means[1])))
    a, b = means[0][both], means[1][both]
    paths = np.stack([pair_top[both], np.flatnonzero(both)], axis=1)
    mean_a = float(a.mean()) if a.size else math.nan
    mean_b = float(b.mean()) if b.size else math.nan
    return _Pairs(a - b, paths, mean_a, mean_b, unmatched)


def paired_difference(
    first: Observations,
    second: Observations,
    design: Design,
    *,
    compare: str = "first - second",
    method: str = "cluster_t",
    confidence: float = 0.95,
    n_boot: int = 2000,
    n_perm: int = 5000,
    resample: int = 1,
    seed: int = 0,
) -> Difference:
    """first - second on matched pairs, clustered at the top level (see the module doc).

    "cluster_t": the pooled mean difference with the cluster-robust SE, t on G - 1 df (with
    one pair per cluster: the paired t test of cluster differences), and its p.
    "percentile" / "bca": the cluster bootstrap (`resample` levels: 1 top clusters, 2 also
    the pairs within them) with the sign-flip p. The sign-flip p is always in
    `p_permutation`: exact over all 2^G flips up to `EXACT_FLIPS` clusters.

    Args:
        first: The first arm's observations.
        second: The second arm's, with the same metric.
        design: The design; `paired_on` names the pairing label.
        compare: The comparison's name, "a - b".
        method: "cluster_t", "percentile" or "bca".
        confidence: The interval's coverage.
        n_boot: Bootstrap draws.
        n_perm: Monte Carlo sign flips (more than `EXACT_FLIPS` clusters).
        resample: Levels the bootstrap resamples (1 or 2).
        seed: Seeds the bootstrap and the flips.

    Raises:
        StatsError: No `paired_on`, metrics differ, a bad option, missing labels, or a
            pairing label that varies within a unit.
    """
    _check(first, second, method, confidence, n_boot, resample)
    if resample > 2:
        raise StatsError(f"resample={resample}: a paired difference has 2 levels (cluster, pair)")
    d, paths, mean_a, mean_b, unmatched = _pairs(first, second, design)
    clusters = np.unique(paths[:, 0], return_inverse=True)[1].reshape(-1)
    g = int(clusters.max()) + 1 if clusters.size else 0
    sums = np.bincount(clusters, d, g)
    counts = np.bincount(clusters, minlength=g).astype(np.float64)
    est, se = iv.pooled_se(sums, counts)
    df = float(g - 1) if g >= 2 else math.nan
    rng = np.random.default_rng(seed)
    fields = dict(
        compare=compare, metric=first.metric, estimate=est, se=se, df=df, n_clusters=g,
        n_units=int(d.size), level=design.top, unit=str(design.paired_on), method=method,
        confidence=confidence, paired=True, mean_first=mean_a, mean_second=mean_b,
        p_permutation=sign_flip_p(sums, counts, rng, n_perm), unmatched=unmatched,
    )  # fmt: skip

    def draw() -> np.ndarray:
        if resample == 1:
            return iv.ratio_draws(sums, counts, rng, n_boot)
        return iv.nested_draws(d, np.stack([clusters, paths[:, 1]], 1), 2, rng, n_boot)

    few = "fewer than 2 clusters" if g < 2 else ""
    return _finish(fields, few, draw, lambda: iv.jackknife_ratio(sums, counts))


def unpaired_difference(
    first: Observations,
    second: Observations,
    design: Design,
    *,
    compare: str = "first - second",
    method: str = "cluster_t",
    confidence: float = 0.95,
    n_boot: int = 2000,
    n_perm: int = 5000,
    resample: int = 1,
    seed: int = 0,
) -> Difference:
    """first - second for arms with independent top clusters (see the module doc).

    "cluster_t": Welch's t on the two arms' cluster-robust SEs with Satterthwaite df.
    "percentile" / "bca": each arm's clusters resampled separately, the permutation p.
    The cluster-label permutation p is always in `p_permutation`.

    Args and Raises: as `paired_difference` (`design.paired_on` is not used).
    """
    _check(first, second, method, confidence, n_boot, resample)
    units = [to_units(o, design) for o in (first, second)]
    if resample > units[0].paths.shape[1]:
        raise StatsError(
            f"resample={resample} exceeds the {units[0].paths.shape[1]} levels to the unit"
        )
    (s1, n1), (s2, n2) = (u.cluster_sums() for u in units)
    (e1, se1), (e2, se2) = iv.pooled_se(s1, n1), iv.pooled_se(s2, n2)
    est, se = e1 - e2, math.hypot(se1, se2)
    g1, g2 = s1.size, s2.size
    few = min(g1, g2) < 2
    df = math.nan if few else _welch_df(se1**2, se2**2, g1, g2)
    rng = np.random.default_rng(seed)
    fields = dict(
        compare=compare, metric=first.metric, estimate=est, se=se, df=df, n_clusters=g1 + g2,
        n_units=sum(int(u.values.size) for u in units), level=design.top, unit=design.unit,
        method=method, confidence=confidence, paired=False, mean_first=e1, mean_second=e2,
        p_permutation=math.nan if few else permutation_p((s1, n1), (s2, n2), rng, n_perm),
    )  # fmt: skip

    def draw() -> np.ndarray:
        if resample == 1:
            return iv.ratio_draws(s1, n1, rng, n_boot) - iv.ratio_draws(s2, n2, rng, n_boot)
        arms = [iv.nested_draws(u.values, u.paths, resample, rng, n_boot) for u in units]
        return arms[0] - arms[1]

    def jackknife() -> np.ndarray:
        return np.concatenate([iv.jackknife_ratio(s1, n1) - e2, e1 - iv.jackknife_ratio(s2, n2)])

    return _finish(fields, "fewer than 2 clusters in an arm" if few else "", draw, jackknife)


def _finish(
    fields: dict[str, Any],
    few: str,
    draw: Callable[[], np.ndarray],
    jackknife: Callable[[], np.ndarray],
) -> Difference:
    """The difference's interval and p by its method (`few`: why there is none).

    Args:
        fields: Every `Difference` field but low, high, p, note, draws and bca.
        few: Non-empty when there are too few clusters for an interval: the note.
        draw: Makes the (B,) bootstrap draws.
        jackknife: Makes the leave-one-cluster-out estimates (BCa's acceleration).
    """
    est, se, df = fields["estimate"], fields["se"], fields["df"]
    method, confidence = fields["method"], fields["confidence"]
    if few:
        return Difference(**fields, low=math.nan, high=math.nan, p=math.nan, note=few)
    p_t = iv.t_p(est, se, df)
    if se == 0:
        note = "no spread between clusters"
        return Difference(**fields, low=est, high=est, p=_agreed(p_t, fields), p_t=p_t, note=note)
    if method == "cluster_t":
        low, high = iv.t_interval(est, se, df, confidence)
        return Difference(**fields, low=low, high=high, p=_agreed(p_t, fields), p_t=p_t)
    draws = draw()
    bca = iv.bca_params(draws, est, jackknife()) if method == "bca" else None
    low, high = iv.bootstrap_interval(draws, confidence, bca)
    p = fields["p_permutation"]
    return Difference(**fields, low=low, high=high, p=p, p_t=p_t, draws=draws, bca=bca)


NORMAL_UNITS = 10
"""Units per cluster from which a cluster mean is taken as normal (by the central limit
theorem) and the cluster t test stands alone (`needs_permutation`)."""


def needs_permutation(se: float, n_clusters: int, n_units: int) -> bool:
    """Whether a verdict on a difference also needs the cluster permutation test to agree.

    The cluster t test assumes roughly normal cluster means. It does not stand alone when
    there is no spread (se = 0: its p would be 0), with 3 clusters or fewer, or, with at
    most `EXACT_FLIPS` clusters, when clusters average fewer than `NORMAL_UNITS` units
    (single binary episodes: t on 0/1 differences with few discordant pairs is more
    liberal than the exact McNemar test, which the sign flip then equals). Clusters that
    average many units (an agent's mean over 100 scenes) have normal means, and their t
    test keeps its power with few clusters (5 agents: a sign flip cannot go below 2/32).
    """
    if se == 0 or n_clusters <= 3:
        return True
    return n_clusters <= EXACT_FLIPS and n_units < NORMAL_UNITS * n_clusters


def _agreed(p_t: float, fields: dict[str, Any]) -> float:
    """The verdicts' p (see `Difference.p`): the t p, or the larger of it and the cluster
    permutation p where `needs_permutation` says the t test does not stand alone."""
    perm = fields["p_permutation"]
    if not (math.isfinite(perm) and math.isfinite(p_t)):
        return p_t
    return max(p_t, perm) if needs_permutation(fields["se"], fields["n_clusters"], fields["n_units"]) else p_t


def _welch_df(v1: float, v2: float, g1: int, g2: int) -> float:
    """Welch–Satterthwaite df of two variances of means from g1 and g2 clusters."""
    if v1 + v2 == 0:
        return float(g1 + g2 - 2)
    return (v1 + v2) ** 2 / (v1**2 / (g1 - 1) + v2**2 / (g2 - 1))


def difference(
    first: Observations, second: Observations, design: Design, **options: object
) -> Difference:
    """`paired_difference` when `design.paired_on` is set, else `unpaired_difference`.

    Args:
        first: The first arm's observations.
        second: The second arm's.
        design: The design.
        **options: Keyword options of the two functions.
    """
    fn = paired_difference if design.paired_on is not None else unpaired_difference
    return fn(first, second, design, **options)  # type: ignore[arg-type]


def _check(
    first: Observations,
    second: Observations,
    method: str,
    confidence: float,
    n_boot: int,
    resample: int,
) -> None:
    check_options(method, confidence, n_boot, resample)
    if method == "gee":
        raise StatsError(
            "method 'gee' is for estimates; differences take cluster_t, percentile or bca"
        )
    if first.metric != second.metric:
        raise StatsError(f"arms hold different metrics: {first.metric!r} vs {second.metric!r}")
