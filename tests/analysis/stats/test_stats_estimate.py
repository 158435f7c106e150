"""analysis.stats.estimate_mean: known answers, statsmodels cross-checks, bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from stats_helpers import DESIGN, cluster_means, clustered, labels
from statsmodels.genmod import cov_struct
from statsmodels.genmod.generalized_estimating_equations import GEE
from statsmodels.regression.linear_model import OLS

from analysis.metrics.stats import wilson_interval
from analysis.stats import Design, Observations, StatsError, estimate_mean
from analysis.stats.intervals import ratio_draws


def test_a_perfectly_clustered_bootstrap_spreads_like_its_clusters_not_its_items() -> None:
    rng = np.random.default_rng(0)
    g, per = 20, 50
    rates = rng.random(g) < 0.4  # every item of a cluster has its cluster's outcome
    y = np.repeat(rates, per).astype(float)
    obs = Observations(
        y, {"episode": np.repeat(np.arange(g), per), "item": np.tile(np.arange(per), g)}
    )
    design = Design(levels=("episode", "item"), unit="item")
    est = estimate_mean(obs, design, method="percentile", bounds=(0, 1), n_boot=4000)
    cluster_sd = rates.std() / math.sqrt(g)  # the bootstrap's own SD of a mean of G clusters
    draws = ratio_draws(*np.array([[r * per for r in rates], [per] * g], float), rng, 4000)
    assert draws.std() == pytest.approx(cluster_sd, rel=0.1)
    assert est.high - est.low == pytest.approx(2 * 1.96 * cluster_sd, rel=0.15)
    low, high = wilson_interval(int(y.sum()), y.size)  # items as independent: ~sqrt(50) too narrow
    assert (est.high - est.low) / (high - low) > 5
    assert est.n_clusters == g and est.n_units == g * per and est.level == "episode"


def test_cluster_t_is_the_t_interval_of_cluster_means_when_balanced() -> None:
    obs = clustered(np.random.default_rng(1), 12)
    est = estimate_mean(obs, DESIGN)
    m = cluster_means(obs)
    ci = stats.ttest_1samp(m, 0).confidence_interval(0.95)
    assert est.estimate == pytest.approx(m.mean())
    assert (est.low, est.high) == pytest.approx((ci.low, ci.high))
    assert est.df == 11 and est.se == pytest.approx(m.std(ddof=1) / math.sqrt(12))


def test_cluster_t_matches_statsmodels_cluster_ols_on_unbalanced_clusters() -> None:
    rng = np.random.default_rng(2)
    obs = clustered(rng, 15, episodes=4)
    keep = rng.random(len(obs)) > 0.35  # unequal cluster sizes
    obs = obs.select(keep)
    est = estimate_mean(obs, DESIGN)
    groups = obs.labels["agent_seed"]
    fit = OLS(obs.values, np.ones((len(obs), 1))).fit(
        cov_type="cluster", cov_kwds={"groups": groups}, use_t=True
    )
    assert est.estimate == pytest.approx(fit.params[0])
    assert est.se == pytest.approx(fit.bse[0], rel=1e-9)
    assert (est.low, est.high) == pytest.approx(tuple(fit.conf_int()[0]), rel=1e-9)


@pytest.mark.parametrize("working", ["exchangeable", "independence"])
def test_gee_method_agrees_with_statsmodels_gee(working: str) -> None:
    obs = clustered(np.random.default_rng(3), 20)
    est = estimate_mean(obs, DESIGN, method="gee", working=working)
    cov = cov_struct.Exchangeable() if working == "exchangeable" else cov_struct.Independence()
    fit = GEE(
        obs.values, np.ones((len(obs), 1)), groups=obs.labels["agent_seed"], cov_struct=cov
    ).fit()
    assert est.estimate == pytest.approx(fit.params[0], rel=1e-6)
    assert est.se == pytest.approx(fit.bse[0], rel=1e-6)
    half = stats.t.ppf(0.975, 19) * fit.bse[0]  # t on G - 1 df, not statsmodels' z
    assert (est.low, est.high) == pytest.approx(
        (fit.params[0] - half, fit.params[0] + half), rel=1e-6
    )
    # the CR1 cluster_t SE is GEE-independence's robust SE times sqrt(G / (G - 1))
    assert estimate_mean(obs, DESIGN).se == pytest.approx(
        estimate_mean(obs, DESIGN, method="gee", working="independence").se * math.sqrt(20 / 19)
    )


def test_bounded_gee_works_on_the_logit_scale() -> None:
    rng = np.random.default_rng(4)
    y = (rng.random(240) < np.repeat(rng.uniform(0.1, 0.6, 12), 20)).astype(float)
    obs = Observations(y, labels(12, 4, 5))
    est = estimate_mean(obs, DESIGN, method="gee", bounds=(0, 1), working="independence")
    assert est.estimate == pytest.approx(y.mean(), rel=1e-6)
    assert 0 < est.low < est.estimate < est.high < 1


def test_fewer_than_two_clusters_give_a_nan_interval() -> None:
    obs = Observations(
        np.array([1.0, 2.0, 3.0]), {"agent_seed": np.zeros(3, int), "episode": np.arange(3)}
    )
    est = estimate_mean(obs, Design(levels=("agent_seed", "episode"), unit="episode"))
    assert est.estimate == 2.0 and math.isnan(est.low) and est.note == "fewer than 2 clusters"
    assert est.to_json()["low"] is None
    empty = Observations(
        np.array([np.nan]), {"agent_seed": np.zeros(1, int), "episode": np.zeros(1, int)}
    )
    assert math.isnan(
        estimate_mean(empty, Design(levels=("agent_seed", "episode"), unit="episode")).estimate
    )


def test_every_value_on_a_bound_gets_a_cluster_level_exact_upper_bound() -> None:
    obs = Observations(np.zeros(60), labels(12, 1, 5))
    for method in ("cluster_t", "percentile", "bca"):
        est = estimate_mean(obs, DESIGN, method=method, bounds=(0, 1))
        assert est.low == 0 and est.high == pytest.approx(1 - 0.025 ** (1 / 12))


def test_bootstrap_is_deterministic_given_a_seed_and_nested_resampling_is_wider() -> None:
    obs = clustered(np.random.default_rng(5), 15)
    a = estimate_mean(obs, DESIGN, method="bca", seed=7)
    assert a == estimate_mean(obs, DESIGN, method="bca", seed=7)
    assert a != estimate_mean(obs, DESIGN, method="bca", seed=8)
    top = estimate_mean(obs, DESIGN, method="percentile", n_boot=1000)
    nested = estimate_mean(obs, DESIGN, method="percentile", n_boot=1000, resample=3)
    assert nested.high - nested.low > top.high - top.low


def test_options_are_checked() -> None:
    obs = clustered(np.random.default_rng(6), 4)
    with pytest.raises(StatsError, match="'wald'"):
        estimate_mean(obs, DESIGN, method="wald")
    with pytest.raises(StatsError, match="outside bounds"):
        estimate_mean(obs, DESIGN, bounds=(0, 1))
    with pytest.raises(StatsError, match="resample=4"):
        estimate_mean(obs, DESIGN, method="percentile", resample=4)
    p = estimate_mean(obs, DESIGN, null=obs.values.mean()).p
    assert p == pytest.approx(1.0)


@st.composite
def _bounded(draw: st.DrawFn) -> tuple[Observations, tuple[float, float]]:
    lo = draw(st.sampled_from([0.0, -1.0]))
    hi = draw(st.sampled_from([1.0, 100.0]))
    g = draw(st.integers(2, 9))
    sizes = draw(st.lists(st.integers(1, 6), min_size=g, max_size=g))
    edge = st.sampled_from([lo, hi])
    inside = st.floats(lo, hi, allow_nan=False)
    vals = [draw(st.lists(st.one_of(edge, inside), min_size=n, max_size=n)) for n in sizes]
    y = np.array([v for vs in vals for v in vs])
    c = np.repeat(np.arange(g), sizes)
    return Observations(
        y, {"agent_seed": c, "episode": np.arange(y.size), "item": np.zeros(y.size)}
    ), (lo, hi)


@settings(max_examples=60, deadline=None)
@given(_bounded(), st.sampled_from(["cluster_t", "percentile", "bca"]))
def test_bounded_intervals_stay_within_their_bounds(case: tuple, method: str) -> None:
    obs, (lo, hi) = case
    est = estimate_mean(obs, DESIGN, method=method, bounds=(lo, hi), n_boot=200)
    assert lo <= est.low <= est.high <= hi
    assert lo <= est.estimate <= hi
