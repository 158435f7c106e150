"""The mean of one metric with a 95% interval clustered at the design's top level."""

from __future__ import annotations

import math
import warnings

import numpy as np

from analysis.stats import intervals as iv
from analysis.stats.design import Design, Observations, Units, to_units
from analysis.stats.errors import StatsError
from analysis.stats.results import METHODS, Estimate

WORKING = ("exchangeable", "independence")
"""GEE working correlations."""


def check_options(method: str, confidence: float, n_boot: int, resample: int) -> None:
    """Raises StatsError naming an unknown method or an out-of-range option."""
    if method not in METHODS:
        raise StatsError(f"method {method!r} is not one of {METHODS}")
    if not 0 < confidence < 1:
        raise StatsError(f"confidence must be in (0, 1), got {confidence}")
    if n_boot < 100:
        raise StatsError(f"n_boot must be at least 100, got {n_boot}")
    if resample < 1:
        raise StatsError(f"resample must be at least 1 (the top level), got {resample}")


def check_bounds(units: Units, bounds: tuple[float, float] | None, metric: str) -> None:
    """Raises StatsError when `bounds` is not (lo < hi) or a unit value lies outside it."""
    if bounds is None:
        return
    lo, hi = bounds
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise StatsError(f"bounds must be finite with lo < hi, got {bounds}")
    outside = units.values[(units.values < lo) | (units.values > hi)]
    if outside.size:
        raise StatsError(f"{metric}: value {float(outside[0])} lies outside bounds {bounds}")


def estimate_mean(
    obs: Observations,
    design: Design,
    *,
    method: str = "cluster_t",
    bounds: tuple[float, float] | None = None,
    confidence: float = 0.95,
    null: float | None = None,
    n_boot: int = 2000,
    resample: int = 1,
    working: str = "exchangeable",
    seed: int = 0,
) -> Estimate:
    """The mean of `obs` over the design's units, its interval clustered at the top level.

    Methods (all deterministic given `seed`):

    * "cluster_t" (default): the pooled mean with the cluster-robust (CR1) SE and t on
      n_clusters - 1 df, which with equal cluster sizes is the t interval of the mean of
      cluster means. With `bounds` the interval is built on the logit scale, so it stays
      inside them. It holds 95% coverage from 12 clusters up (see bench/stats_bench.py).
    * "percentile" / "bca": the cluster bootstrap, resampling top clusters whole
      (`resample` = 2 or more also resamples that many levels, top first: see
      `analysis.stats.intervals`). Naturally inside any bounds. Under-covers with few
      clusters (about 0.90-0.92 with 12); prefer "cluster_t" below about 30 clusters.
    * "gee": statsmodels GEE, intercept only, grouped by top cluster with a `working`
      ("exchangeable" or "independence") correlation and its robust sandwich SE; logit
      link (quasi-binomial) when `bounds` are given. The interval uses t on
      n_clusters - 1 df rather than statsmodels' normal quantile.

    With fewer than 2 clusters the interval and p are NaN (note "fewer than 2 clusters");
    with every value on one bound the interval is `intervals.at_bound_interval`'s.

    Args:
        obs: The observations (NaN values are dropped).
        design: Its design; `design.unit` values are averaged from finer observations.
        method: One of `METHODS`.
        bounds: (lo, hi) the metric lies in (a rate: (0, 1)); the interval stays inside.
        confidence: The interval's coverage.
        null: A value to test the mean against (two-sided `p`); None leaves p NaN.
        n_boot: Bootstrap draws.
        resample: Levels the bootstrap resamples, from the top (1: top clusters only).
        working: GEE working correlation, one of `WORKING`.
        seed: Seeds the bootstrap.

    Returns:
        The `Estimate`.

    Raises:
        StatsError: An unknown method or working correlation, a bad option, missing labels,
            or a value outside `bounds`.
    """
    check_options(method, confidence, n_boot, resample)
    if working not in WORKING:
        raise StatsError(f"working correlation {working!r} is not one of {WORKING}")
    units = to_units(obs, design)
    check_bounds(units, bounds, obs.metric)
    if resample > units.paths.shape[1]:
        raise StatsError(
            f"resample={resample} exceeds the {units.paths.shape[1]} levels to the unit"
        )
    sums, counts = units.cluster_sums()
    est, se = iv.pooled_se(sums, counts)
    g = units.n_clusters
    df = float(g - 1) if g >= 2 else math.nan

    def result(
        estimate: float, low: float, high: float, p: float, se_: float, note: str = ""
    ) -> Estimate:
        return Estimate(
            metric=obs.metric, estimate=estimate, low=low, high=high, p=p, se=se_, df=df,
            n_clusters=g, n_units=int(units.values.size), level=design.top, unit=design.unit,
            method=method, confidence=confidence, bounds=bounds, note=note,
        )  # fmt: skip

    if g < 2:
        return result(est, math.nan, math.nan, math.nan, math.nan, "fewer than 2 clusters")
    p_t = iv.t_p(est, se, df, null=null) if null is not None else math.nan
    edge = iv.at_bound_interval(est, bounds, g, confidence) if bounds is not None else None
    if edge is not None:
        return result(est, *edge, p_t, se, "every value on a bound")
    if se == 0:
        return result(est, est, est, p_t, se, "no spread between clusters")
    if method == "cluster_t":
        if bounds is not None:
            low, high = iv.logit_t_interval(est, se, df, confidence, bounds)
        else:
            low, high = iv.t_interval(est, se, df, confidence)
        return result(est, low, high, p_t, se)
    if method == "gee":
        return result(*_gee(units, bounds, confidence, working, null))
    rng = np.random.default_rng(seed)
    if resample == 1:
        draws = iv.ratio_draws(sums, counts, rng, n_boot)
    else:
        draws = iv.nested_draws(units.values, units.paths, resample, rng, n_boot)
    bca = iv.bca_params(draws, est, iv.jackknife_ratio(sums, counts)) if method == "bca" else None
    low, high = iv.bootstrap_interval(draws, confidence, bca)
    p = iv.bootstrap_p(draws, null) if null is not None else math.nan
    return result(est, low, high, p, se)


def _gee(
    units: Units,
    bounds: tuple[float, float] | None,
    confidence: float,
    working: str,
    null: float | None,
) -> tuple[float, float, float, float, float]:
    """(estimate, low, high, p, se) of GEE (statsmodels imported here: only it needs it)."""
    from statsmodels.genmod import cov_struct, families
    from statsmodels.genmod.generalized_estimating_equations import GEE
    from statsmodels.tools.sm_exceptions import ConvergenceWarning, DomainWarning

    y = units.values
    family: families.Family = families.Gaussian()
    if bounds is not None:
        lo, hi = bounds
        y = (y - lo) / (hi - lo)
        family = families.Binomial()
    cov = cov_struct.Exchangeable() if working == "exchangeable" else cov_struct.Independence()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", (ConvergenceWarning, DomainWarning, RuntimeWarning))
        fit = GEE(
            y, np.ones((y.size, 1)), groups=units.clusters, family=family, cov_struct=cov
        ).fit()
    eta, se_eta = float(fit.params[0]), float(fit.bse[0])
    df = float(units.n_clusters - 1)
    low, high = iv.t_interval(eta, se_eta, df, confidence)
    est, se = eta, se_eta
    if bounds is not None:  # back from the logit scale (delta-method SE)
        lo, hi = bounds
        mu = 1 / (1 + math.exp(-eta))
        est, se = lo + (hi - lo) * mu, (hi - lo) * mu * (1 - mu) * se_eta
        low, high = (lo + (hi - lo) / (1 + math.exp(-x)) for x in (low, high))
    p = iv.t_p(est, se, df, null=null) if null is not None else math.nan
    return est, low, high, p, se
