"""analysis.stats.Family: Holm / BH as statsmodels computes them, adjusted intervals, resolved."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from statsmodels.stats.multitest import multipletests

from analysis.stats import Difference, Family, StatsError, adjust_p, interval_at


def t_difference(
    name: str, estimate: float, se: float, g: int = 20, metric: str = "success"
) -> Difference:
    """A cluster-t difference with the given estimate and SE over `g` clusters."""
    df = g - 1.0
    if g < 2:
        nan = math.nan
        return Difference(
            name,
            metric,
            estimate,
            nan,
            nan,
            nan,
            nan,
            nan,
            g,
            g,
            "agent_seed",
            "scene_seed",
            "cluster_t",
            0.95,
            True,
            nan,
            nan,
        )
    half = stats.t.ppf(0.975, df) * se
    p = float(2 * stats.t.sf(abs(estimate) / se, df))
    return Difference(
        name,
        metric,
        estimate,
        estimate - half,
        estimate + half,
        p,
        se,
        df,
        g,
        5 * g,
        "agent_seed",
        "scene_seed",
        "cluster_t",
        0.95,
        True,
        estimate,
        0.0,
    )


@settings(max_examples=12, deadline=None)  # multipletests' Holm runs gc.collect(): slow
@given(
    st.lists(
        st.one_of(st.floats(0, 1), st.sampled_from([0.01, 0.04, 0.5])), min_size=1, max_size=12
    ),
    st.sampled_from(["holm", "fdr_bh"]),
)
def test_adjusted_p_equal_statsmodels_multipletests(p: list[float], correction: str) -> None:
    expected = multipletests(p, alpha=0.05, method=correction)[1]
    assert adjust_p(p, correction) == pytest.approx(expected, abs=1e-12)


def test_ties_and_ones_adjust_as_statsmodels_does() -> None:
    p = [0.01, 0.01, 0.04, 1.0, 0.03, 0.04, 0.2]
    for correction in ("holm", "fdr_bh"):
        assert adjust_p(p, correction) == pytest.approx(multipletests(p, method=correction)[1])


def test_nan_p_counts_as_one_and_stays_nan() -> None:
    out = adjust_p([0.01, math.nan, 0.02], "holm")
    assert math.isnan(out[1])
    assert out[[0, 2]] == pytest.approx(multipletests([0.01, 1.0, 0.02], method="holm")[1][[0, 2]])
    with pytest.raises(StatsError, match="'bonferoni'"):
        adjust_p([0.1], "bonferoni")


def test_a_family_names_its_size_adjusts_and_widens_intervals() -> None:
    tests = (
        t_difference("a - b", 0.20, 0.05),
        t_difference("a - c", 0.09, 0.04),
        t_difference("b - c", 0.01, 0.05),
    )
    result = Family("table 1", tests).adjust()
    assert result.size == 3 and result.correction == "holm"
    assert [r.p_adjusted for r in result.tests] == pytest.approx(
        multipletests([t.p for t in tests], method="holm")[1]
    )
    first = result.tests[0]
    assert first.confidence == pytest.approx(1 - 0.05 / 3)
    assert first.low < tests[0].low and first.high > tests[0].high
    assert (first.low, first.high) == pytest.approx(interval_at(tests[0], 1 - 0.05 / 3))
    assert result.resolved == ["a - b: success"]
    doc = result.to_json()
    assert doc["size"] == 3 and doc["tests"][0]["adjusted"]["resolved"] is True


def test_resolved_needs_both_the_adjusted_p_and_the_adjusted_interval() -> None:
    # Holm's step-down rejects the second test (p_holm = 2 p < 0.05) while Bonferroni's 1 - alpha/3
    # interval still holds 0: not resolved
    tests = (
        t_difference("a - b", 1.0, 0.05),
        t_difference("a - c", 0.13, 0.0555, g=200),
        t_difference("b - c", 0.0, 0.1),
    )
    result = Family("t", tests).adjust()
    second = result.tests[1]
    assert second.p_adjusted < 0.05 and second.low < 0 and not second.resolved


def test_bh_intervals_use_the_rejection_count() -> None:
    tests = tuple(t_difference(f"a - x{i}", e, 0.05) for i, e in enumerate([0.3, 0.25, 0.0, 0.01]))
    result = Family("bh", tests, correction="fdr_bh").adjust()
    assert result.tests[0].confidence == pytest.approx(1 - 0.05 * 2 / 4)
    assert result.resolved == ["a - x0: success", "a - x1: success"]


def test_bootstrap_intervals_are_widened_from_their_draws() -> None:
    draws = np.random.default_rng(0).normal(0.3, 0.1, 5000)
    low, high = np.quantile(draws, [0.025, 0.975])
    d = Difference(
        "a - b",
        "reward",
        0.3,
        low,
        high,
        0.001,
        0.1,
        19,
        20,
        100,
        "agent_seed",
        "item",
        "percentile",
        0.95,
        False,
        0.3,
        0.0,
        draws=draws,
    )
    assert interval_at(d, 0.99) == pytest.approx(tuple(np.quantile(draws, [0.005, 0.995])))


def test_untestable_rows_count_in_the_family_and_names_must_be_distinct() -> None:
    tests = (t_difference("a - b", 0.2, 0.05), t_difference("a - c", 0.2, 0.05, g=1))
    result = Family("f", tests).adjust()
    assert (
        result.size == 2 and math.isnan(result.tests[1].p_adjusted) and not result.tests[1].resolved
    )
    assert result.tests[0].p_adjusted == pytest.approx(2 * tests[0].p)
    with pytest.raises(StatsError, match="twice"):
        Family("dup", (tests[0], tests[0]))
    with pytest.raises(StatsError, match="'sidak'"):
        Family("f", tests, correction="sidak")
