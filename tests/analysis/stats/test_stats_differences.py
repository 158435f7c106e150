"""analysis.stats differences: pairing inside the clustering, cluster tests, MixedLM check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from stats_helpers import DESIGN, PAIRED, cluster_means, clustered, labels
from statsmodels.regression.mixed_linear_model import MixedLM

from analysis.stats import (
    Design,
    Observations,
    StatsError,
    difference,
    paired_difference,
    sign_flip_p,
    unpaired_difference,
)


def _arms(seed: int, g: int, effect: float) -> tuple[Observations, Observations]:
    """Two arms on the same agent seeds and scenes: shared agent and scene effects."""
    rng = np.random.default_rng(seed)
    base = clustered(rng, g, agent_sd=1.0, episode_sd=1.0, noise_sd=0.3)
    arm = rng.normal(0, 0.2, g)[np.asarray(base.labels["agent_seed"])]  # agent x arm variation
    second = Observations(base.values + rng.normal(0, 0.3, len(base)), base.labels, "reward")
    first = Observations(
        base.values + effect + arm + rng.normal(0, 0.3, len(base)), base.labels, "reward"
    )
    return first, second


def test_paired_cluster_t_is_the_t_test_of_cluster_differences() -> None:
    a, b = _arms(0, 12, 0.2)
    d = paired_difference(a, b, PAIRED, compare="a - b")
    diffs = cluster_means(a) - cluster_means(b)
    t = stats.ttest_1samp(diffs, 0)
    ci = t.confidence_interval(0.95)
    assert d.estimate == pytest.approx(diffs.mean())
    assert (d.low, d.high, d.p_t) == pytest.approx((ci.low, ci.high, t.pvalue))
    assert d.p == max(d.p_t, d.p_permutation)  # a verdict needs both tests (12 clusters)
    assert d.n_clusters == 12 and d.n_units == 36 and d.paired and d.unit == "scene_seed"
    assert d.name == "a - b: reward" and d.to_json()["name"] == "a - b: reward"
    assert "draws" not in d.to_json()


def test_pairing_removes_shared_scene_variance_that_an_unpaired_test_keeps() -> None:
    a, b = _arms(1, 12, 0.3)
    paired = paired_difference(a, b, PAIRED)
    unpaired = unpaired_difference(a, b, DESIGN)
    assert paired.estimate == pytest.approx(unpaired.estimate)
    assert paired.se < unpaired.se / 2


def test_the_bootstrap_resamples_whole_clusters_of_both_arms_together() -> None:
    # every pair within a cluster has that cluster's difference: the spread is the clusters'
    g, scenes = 10, 8
    lab = labels(g, scenes, 1)
    per_cluster = np.linspace(-1, 2, g)
    a = Observations(per_cluster[lab["agent_seed"]] + lab["scene_seed"], lab)
    b = Observations(lab["scene_seed"].astype(float), lab)
    d = paired_difference(a, b, PAIRED, method="percentile", n_boot=4000)
    sd = per_cluster.std() / math.sqrt(g)
    assert d.draws is not None and d.draws.std() == pytest.approx(sd, rel=0.1)
    t = paired_difference(a, b, PAIRED)
    assert t.se == pytest.approx(per_cluster.std(ddof=1) / math.sqrt(g))


def test_sign_flip_is_exact_with_few_clusters() -> None:
    rng = np.random.default_rng(0)
    sums, counts = np.arange(1.0, 9.0), np.ones(8)
    assert sign_flip_p(sums, counts, rng, 100) == pytest.approx(2 / 256)
    assert sign_flip_p(np.array([1.0, -1.0]), np.ones(2), rng, 100) == 1.0
    assert math.isnan(sign_flip_p(np.ones(1), np.ones(1), rng, 100))
    big = rng.normal(size=40)
    p = sign_flip_p(big, np.ones(40), np.random.default_rng(1), 4000)
    assert p == pytest.approx(stats.ttest_1samp(big, 0).pvalue, abs=0.05)


def test_paired_difference_agrees_with_mixedlm_random_intercept_per_cluster() -> None:
    rng = np.random.default_rng(3)
    g, scenes = 30, 6
    lab = labels(g, scenes, 1)
    c = lab["agent_seed"]
    cluster = rng.normal(0, 1.0, g)[c]
    b = Observations(cluster + rng.normal(0, 0.5, c.size), lab)
    a = Observations(cluster + 0.25 + rng.normal(0, 0.5, c.size), lab)
    d = paired_difference(a, b, PAIRED)
    y = np.concatenate([a.values, b.values])
    x = np.column_stack([np.ones(y.size), np.r_[np.ones(c.size), np.zeros(c.size)]])
    fit = MixedLM(y, x, groups=np.concatenate([c, c])).fit()
    assert d.estimate == pytest.approx(fit.params[1], abs=1e-6)
    assert d.se == pytest.approx(fit.bse[1], rel=0.3)
    low, high = fit.conf_int()[1]
    assert (d.low, d.high) == pytest.approx((low, high), abs=0.1)


def test_unpaired_is_welch_on_cluster_means_and_has_a_permutation_p() -> None:
    rng = np.random.default_rng(4)
    a, b = clustered(rng, 12, shift=0.4), clustered(rng, 15)
    d = unpaired_difference(a, b, DESIGN, compare="a - b")
    w = stats.ttest_ind(cluster_means(a), cluster_means(b), equal_var=False)
    ci = w.confidence_interval(0.95)
    assert (d.estimate, d.low, d.high, d.p_t) == pytest.approx(
        (cluster_means(a).mean() - cluster_means(b).mean(), ci.low, ci.high, w.pvalue)
    )
    assert d.p == d.p_t  # 27 clusters: the t reference holds
    assert d.df == pytest.approx(w.df) and d.n_clusters == 27 and not d.paired
    assert d.p_permutation == pytest.approx(d.p, abs=0.1)
    boot = unpaired_difference(a, b, DESIGN, method="bca")
    assert boot.p == boot.p_permutation and boot.low < d.estimate < boot.high


def test_difference_dispatches_on_the_design_and_keys_are_matched() -> None:
    a, b = _arms(5, 6, 0.0)
    assert difference(a, b, PAIRED).paired and not difference(a, b, DESIGN).paired
    keep = a.labels["scene_seed"] != 1000  # one scene of cluster 0 only in the second arm
    a1 = a.select(keep)
    d = paired_difference(a1, b, PAIRED)
    assert d.unmatched == 1 and d.n_units == 6 * 3 - 1


def test_degenerate_and_bad_inputs() -> None:
    lab = labels(1, 3, 2)
    one = Observations(np.ones(6), lab)
    d = paired_difference(one, Observations(np.zeros(6), lab), PAIRED)
    assert math.isnan(d.low) and d.note == "fewer than 2 clusters" and d.estimate == 1.0
    lab = labels(3, 2, 1)
    same = paired_difference(Observations(np.ones(6), lab), Observations(np.zeros(6), lab), PAIRED)
    assert (same.low, same.high, same.p_t) == (1.0, 1.0, 0.0)
    assert same.p == 0.25  # no spread is not proof: 3 clusters all one way is 2 / 2^3 by sign flips
    with pytest.raises(StatsError, match="paired_on"):
        paired_difference(one, one, DESIGN)
    with pytest.raises(StatsError, match="different metrics"):
        paired_difference(one, Observations(np.ones(6), labels(1, 3, 2), "success"), PAIRED)
    with pytest.raises(StatsError, match="'gee' is for estimates"):
        unpaired_difference(one, one, DESIGN, method="gee")
    by_item = Design(levels=("agent_seed", "episode"), unit="episode", paired_on="item")
    lab = labels(2, 2, 2)
    with pytest.raises(StatsError, match="'item' varies within one 'episode'"):
        paired_difference(Observations(np.ones(8), lab), Observations(np.ones(8), lab), by_item)
