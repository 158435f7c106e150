"""analysis.stats.judge: confirmed, refuted, indeterminate and exploratory on constructed data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from stats_helpers import PAIRED, labels
from test_stats_family import t_difference

from analysis.stats import Family, Hypothesis, Observations, StatsError, judge, paired_difference

BEFORE, DURING, AFTER = "2026-03-01T09:00:00+00:00", "2026-03-02T09:00:00+00:00", "2026-03-03T09:00"


def _hyp(
    compare: str,
    direction: str = ">",
    margin: float = 0.05,
    fixed_at: str = BEFORE,
    metric: str = "success",
) -> Hypothesis:
    return Hypothesis(
        compare=compare, metric=metric, direction=direction, margin=margin, fixed_at=fixed_at
    )


def _verdicts(tests: tuple, hypotheses: list[Hypothesis], **kwargs: object) -> dict[str, object]:
    return {v.name: v for v in judge(Family("f", tests, **kwargs), hypotheses, evaluated_at=DURING)}


def test_a_clear_effect_in_the_stated_direction_is_confirmed() -> None:
    rng = np.random.default_rng(0)
    lab = labels(20, 5, 1)
    b = Observations((rng.random(100) < 0.4).astype(float), lab, "success")
    a = Observations(np.maximum(b.values, rng.random(100) < 0.5), lab, "success")
    d = paired_difference(a, b, PAIRED, compare="a - b")
    v = _verdicts((d,), [_hyp("a-b")])["a - b: success"]
    assert v.verdict == "confirmed" and v.resolved and v.family_size == 1
    assert v.p == pytest.approx(d.p / 2) and v.low > 0 and v.confidence == pytest.approx(0.90)
    assert v.label.startswith("confirmed: one-sided p")
    assert v.to_json()["hypothesis"]["direction"] == ">"


def test_the_wrong_direction_or_equivalence_refutes() -> None:
    tests = (t_difference("a - b", -0.3, 0.05), t_difference("a - c", 0.001, 0.01))
    v = _verdicts(tests, [_hyp("a - b"), _hyp("a - c", margin=0.05)])
    assert (
        v["a - b: success"].verdict == "refuted" and "wholly below 0" in v["a - b: success"].reason
    )
    assert (
        v["a - c: success"].verdict == "refuted"
        and "equivalent within +/-0.05" in v["a - c: success"].reason
    )
    tost = max(stats.t.sf((0.001 + 0.05) / 0.01, 19), stats.t.cdf((0.001 - 0.05) / 0.01, 19))
    assert v["a - c: success"].p_equivalence == pytest.approx(min(1, 2 * tost))  # Holm over 2


def test_a_small_noisy_difference_is_indeterminate_with_its_detectable_effect() -> None:
    d = t_difference("a - b", 0.03, 0.05)
    v = _verdicts((d,), [_hyp("a - b", margin=0.02)])["a - b: success"]
    mde = (stats.t.ppf(0.95, 19) + stats.t.ppf(0.8, 19)) * 0.05
    assert v.verdict == "indeterminate" and v.mde == pytest.approx(mde)
    assert v.reason == f"minimum detectable effect {mde:.3g} at 80% power"
    two = _verdicts((d,), [_hyp("a - b", direction="!=", margin=0.02)])["a - b: success"]
    assert two.mde == pytest.approx((stats.t.ppf(0.975, 19) + stats.t.ppf(0.8, 19)) * 0.05)


def test_fewer_than_two_clusters_is_indeterminate() -> None:
    v = _verdicts((t_difference("a - b", 0.5, 0.1, g=1),), [_hyp("a - b")])["a - b: success"]
    assert v.label == "indeterminate: fewer than 2 clusters"


def test_unregistered_and_late_hypotheses_are_exploratory() -> None:
    tests = (t_difference("a - b", 0.3, 0.05), t_difference("a - c", 0.3, 0.05))
    v = _verdicts(tests, [_hyp("a - c", fixed_at=AFTER)])
    assert v["a - b: success"].label == "exploratory: not pre-registered"
    late = v["a - c: success"]
    assert late.verdict == "exploratory" and late.reason.startswith(
        "demoted: fixed at 2026-03-03T09:00"
    )
    assert late.resolved and late.family_size == 2
    assert late.p_adjusted == pytest.approx(2 * tests[1].p)


def test_the_confirmatory_family_is_corrected_together_and_missing_tests_count() -> None:
    d = t_difference(
        "a - b", 0.11, 0.05
    )  # one-sided p ~ 0.02: confirmed alone, not with 3 hypotheses
    alone = _verdicts((d,), [_hyp("a - b")])["a - b: success"]
    assert alone.verdict == "confirmed"
    out = judge(
        Family("f", (d,)), [_hyp("a - b"), _hyp("a - c"), _hyp("a - d")], evaluated_at=DURING
    )
    assert [v.name for v in out] == ["a - b: success", "a - c: success", "a - d: success"]
    assert out[0].verdict == "indeterminate" and out[0].family_size == 3
    assert out[1].label == "indeterminate: no test of it in the family"
    assert math.isnan(out[1].estimate) and out[1].to_json()["estimate"] is None


def test_bad_hypotheses_are_refused() -> None:
    with pytest.raises(StatsError, match="'>='"):
        _hyp("a - b", direction=">=")
    with pytest.raises(StatsError, match="margin"):
        _hyp("a - b", margin=-1)
    with pytest.raises(ValueError, match="'yesterday'"):
        _hyp("a - b", fixed_at="yesterday")
    with pytest.raises(StatsError, match="two hypotheses"):
        judge(Family("f", ()), [_hyp("a - b"), _hyp("a-b")], evaluated_at=DURING)
