"""Pre-registered hypotheses and their verdicts: confirmed, refuted, indeterminate, exploratory.

A `Hypothesis` fixes, before the evaluation, a comparison ("a - b"), a metric, a direction
and an equivalence margin. `judge` matches each to the family's test of the same compare
and metric (spaces in `compare` ignored) and gives every test and hypothesis a `Verdict`:

* The *confirmatory* family is the hypotheses fixed no later than `evaluated_at`; their
  tests are corrected together with the family's correction (m = their number, a
  hypothesis without a usable test counted as p = 1).
* confirmed: the one-sided t test in the stated direction (two-sided for "!=") has an
  adjusted p < alpha, and the matching adjusted bound clears 0 in that direction
  (one-sided bound at 1 - alpha/m for Holm; `family.adjusted_confidence`).
* refuted: equivalence by TOST within +/- margin, its p adjusted the same way, < alpha; or
  the adjusted two-sided interval lies wholly on the wrong side of 0.
* indeterminate: neither; the reason gives the minimum detectable effect at 80% power,
  (t_{df, 1 - alpha'} + t_{df, 0.8}) * SE with alpha' the per-test level above (halved for
  "!="), SE the cluster-level SE. With fewer than 2 clusters: "fewer than 2 clusters".
* exploratory: a test no hypothesis names, or whose hypothesis was fixed after
  `evaluated_at` (demoted, with the reason). Judged as `Family.adjust` judges it (two-sided,
  the whole family), never confirmed or refuted.

Tests and bounds use each test's SE and df (t on the cluster level) whatever its interval
method; the bounds come from the test's own method (`family.interval_at`). Times are ISO
8601; one without a time zone is taken as UTC.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Sequence
from typing import Any

from scipy import stats

from analysis.stats.differences import needs_permutation
from analysis.stats.errors import StatsError
from analysis.stats.family import (
    Family,
    adjust_p,
    adjusted_confidence,
    excludes_zero,
    interval_at,
)
from analysis.stats.results import Difference, json_value

DIRECTIONS: tuple[str, ...] = (">", "<", "!=")
VERDICTS: tuple[str, ...] = ("confirmed", "refuted", "indeterminate", "exploratory")
POWER = 0.80
"""The power at which the minimum detectable effect is quoted."""


def parse_time(value: str | dt.datetime, *, field: str = "time") -> dt.datetime:
    """An ISO 8601 time (or datetime) as an aware datetime; naive ones are UTC.

    Raises:
        StatsError: `value` is not ISO 8601 (naming `field` and the value).
    """
    if isinstance(value, str):
        try:
            value = dt.datetime.fromisoformat(value)
        except ValueError as err:
            raise StatsError(f"{field} {value!r} is not an ISO 8601 time") from err
    return value if value.tzinfo is not None else value.replace(tzinfo=dt.UTC)


def _key(compare: str, metric: str) -> tuple[str, str]:
    return "".join(compare.split()), metric


@dataclasses.dataclass(frozen=True)
class Hypothesis:
    """A pre-registered hypothesis about one comparison.

    Attributes:
        compare: The comparison, "a - b" (matches `Difference.compare`).
        metric: The metric ("success").
        direction: ">" (a - b > 0), "<" or "!=".
        margin: Equivalence margin (>= 0): |a - b| < margin counts as no effect.
        fixed_at: ISO 8601 time the hypothesis was written down.
    """

    compare: str
    metric: str
    direction: str
    margin: float
    fixed_at: str

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise StatsError(f"Hypothesis.direction {self.direction!r} is not one of {DIRECTIONS}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise StatsError(f"Hypothesis.margin must be finite and >= 0, got {self.margin}")
        if not self.compare.strip() or not self.metric:
            raise StatsError(
                f"Hypothesis needs a compare and a metric, got {self.compare!r}, {self.metric!r}"
            )
        parse_time(self.fixed_at, field="Hypothesis.fixed_at")

    @property
    def name(self) -> str:
        """The name of the test it is about: "<compare>: <metric>"."""
        return f"{self.compare}: {self.metric}"


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The verdict on one test or hypothesis.

    Attributes:
        name: "<compare>: <metric>".
        verdict: One of `VERDICTS`.
        reason: Why, in words ("fewer than 2 clusters", "minimum detectable effect 0.12 ...").
        estimate: The difference (NaN without a test).
        low: Lower end of the interval judged (at `confidence`).
        high: Upper end.
        confidence: The judged interval's level (adjusted for the family).
        p: The raw p (one-sided for a directional hypothesis).
        p_adjusted: p after the correction.
        p_equivalence: The TOST p after the correction (NaN for exploratory tests).
        mde: Minimum detectable effect at 80% power (NaN unless computed).
        family_size: m of the family corrected over.
        correction: The correction.
        n_clusters: The test's top clusters.
        resolved: Exploratory: the family's resolved flag; otherwise verdict == confirmed.
        hypothesis: The hypothesis judged, if any.
    """

    name: str
    verdict: str
    reason: str
    estimate: float
    low: float
    high: float
    confidence: float
    p: float
    p_adjusted: float
    p_equivalence: float
    mde: float
    family_size: int
    correction: str
    n_clusters: int
    resolved: bool
    hypothesis: Hypothesis | None = None

    @property
    def label(self) -> str:
        """The verdict with its reason: "<verdict>: <reason>"."""
        return f"{self.verdict}: {self.reason}"

    def to_json(self) -> dict[str, Any]:
        """The verdict as a JSON object."""
        out = {f.name: json_value(getattr(self, f.name)) for f in dataclasses.fields(self)}
        out["hypothesis"] = dataclasses.asdict(self.hypothesis) if self.hypothesis else None
        out["label"] = self.label
        return out


def _directional_p(test: Difference, sign: int) -> float:
    """One-sided p of sign * difference > 0: the larger of the t p and the one-sided cluster
    permutation p (half the two-sided one on the stated side), as `Difference.p` agrees the
    two; NaN without a usable SE."""
    est, se, df = test.estimate, test.se, test.df
    if not (math.isfinite(se) and math.isfinite(df)):
        return math.nan
    p_t = (0.0 if sign * est > 0 else 1.0) if se == 0 else float(stats.t.sf(sign * est / se, df))
    perm = test.p_permutation
    if not math.isfinite(perm) or not needs_permutation(test.se, test.n_clusters, test.n_units):
        return p_t
    p_perm = perm / 2 if sign * est > 0 else 1 - perm / 2
    return max(p_t, p_perm)


def _tost_p(test: Difference, margin: float) -> float:
    """The TOST p of |difference| < margin: the larger of the two one-sided p values."""
    est, se, df = test.estimate, test.se, test.df
    if not (math.isfinite(se) and math.isfinite(df)):
        return math.nan
    if se == 0:  # no spread to bound the difference with: equivalence is not shown
        return math.nan
    return float(max(stats.t.sf((est + margin) / se, df), stats.t.cdf((est - margin) / se, df)))


def judge(
    family: Family, hypotheses: Sequence[Hypothesis], *, evaluated_at: str | dt.datetime
) -> list[Verdict]:
    """The verdict on every test of `family` and every hypothesis (see the module doc).

    Args:
        family: The tests and their correction.
        hypotheses: The pre-registered hypotheses (at most one per compare and metric).
        evaluated_at: When the evaluation began; hypotheses fixed later are exploratory.

    Returns:
        One verdict per test in the family's order, then one per hypothesis that no test
        matched ("indeterminate: no test of it in the family").

    Raises:
        StatsError: Two hypotheses about one test, or a time that is not ISO 8601.
    """
    began = parse_time(evaluated_at, field="evaluated_at")
    by_key: dict[tuple[str, str], Hypothesis] = {}
    for h in hypotheses:
        if _key(h.compare, h.metric) in by_key:
            raise StatsError(f"two hypotheses about {h.name!r}")
        by_key[_key(h.compare, h.metric)] = h
    tests = {_key(t.compare, t.metric): t for t in family.tests}
    if len(tests) < family.size:
        raise StatsError(f"family {family.name!r} holds two tests that differ only in spaces")
    timely = [h for h in hypotheses if parse_time(h.fixed_at) <= began]
    confirm = {
        _key(h.compare, h.metric): v
        for h, v in zip(timely, _confirm(family, timely, tests), strict=True)
    }
    explore = family.adjust()
    out: list[Verdict] = []
    for adjusted in explore.tests:
        t = adjusted.test
        key = _key(t.compare, t.metric)
        if key in confirm:
            out.append(confirm.pop(key))
            continue
        h = by_key.get(key)
        if h is None:
            reason = "not pre-registered"
        else:
            reason = (
                f"demoted: fixed at {h.fixed_at}, after the evaluation began at {began.isoformat()}"
            )
        out.append(
            Verdict(
                name=t.name, verdict="exploratory", reason=reason, estimate=t.estimate,
                low=adjusted.low, high=adjusted.high, confidence=adjusted.confidence, p=t.p,
                p_adjusted=adjusted.p_adjusted, p_equivalence=math.nan, mde=math.nan,
                family_size=explore.size, correction=family.correction, n_clusters=t.n_clusters,
                resolved=adjusted.resolved, hypothesis=h,
            )
        )  # fmt: skip
    return out + list(confirm.values())


def _confirm(
    family: Family, timely: Sequence[Hypothesis], tests: dict[tuple[str, str], Difference]
) -> list[Verdict]:
    """The confirmatory verdicts of `timely`, corrected together."""
    found = [tests.get(_key(h.compare, h.metric)) for h in timely]
    signs = [{">": 1, "<": -1, "!=": 0}[h.direction] for h in timely]
    p_raw = [
        math.nan
        if t is None
        else t.p
        if s == 0
        else _directional_p(t, s)
        for t, s in zip(found, signs, strict=True)
    ]
    tost = [
        math.nan if t is None else _tost_p(t, h.margin) for t, h in zip(found, timely, strict=True)
    ]
    alpha, correction, m = family.alpha, family.correction, len(timely)
    p_adj = adjust_p(p_raw, correction, alpha)
    tost_adj = adjust_p(tost, correction, alpha)
    one_sided = adjusted_confidence(p_adj, correction, alpha, sides=1)
    two_sided = adjusted_confidence(p_adj, correction, alpha, sides=2)
    out = []
    for h, t, s, p, pa, pe in zip(timely, found, signs, p_raw, p_adj, tost_adj, strict=True):
        if t is None:
            nan = math.nan
            out.append(
                Verdict(
                    name=h.name, verdict="indeterminate", reason="no test of it in the family",
                    estimate=nan, low=nan, high=nan, confidence=nan, p=nan, p_adjusted=nan,
                    p_equivalence=nan, mde=nan, family_size=m, correction=correction,
                    n_clusters=0, resolved=False, hypothesis=h,
                )
            )  # fmt: skip
            continue
        confidence = one_sided if s else two_sided
        low, high = interval_at(t, confidence)
        verdict, reason, mde = _decide(
            h, t, s, (low, high), interval_at(t, two_sided), pa, pe, family, m, confidence
        )
        out.append(
            Verdict(
                name=t.name, verdict=verdict, reason=reason, estimate=t.estimate, low=low,
                high=high, confidence=confidence, p=p, p_adjusted=float(pa),
                p_equivalence=float(pe), mde=mde, family_size=m, correction=correction,
                n_clusters=t.n_clusters, resolved=verdict == "confirmed", hypothesis=h,
            )
        )  # fmt: skip
    return out


def _decide(
    h: Hypothesis,
    t: Difference,
    sign: int,
    bounds: tuple[float, float],
    wide: tuple[float, float],
    p_adjusted: float,
    p_equivalence: float,
    family: Family,
    m: int,
    confidence: float,
) -> tuple[str, str, float]:
    """(verdict, reason, minimum detectable effect or NaN) of one confirmatory hypothesis.

    Args:
        h: The hypothesis.
        t: Its test.
        sign: +1 for ">", -1 for "<", 0 for "!=".
        bounds: The interval at `confidence` (one end is the one-sided bound when sign != 0).
        wide: The adjusted two-sided interval.
        p_adjusted: The adjusted (one-sided when sign != 0) p.
        p_equivalence: The adjusted TOST p.
        family: The family (alpha, correction).
        m: The confirmatory family's size.
        confidence: The level of `bounds`.
    """
    alpha, correction = family.alpha, family.correction
    low, high = bounds
    clears = (low > 0) if sign > 0 else (high < 0) if sign < 0 else excludes_zero(low, high)
    if t.n_clusters < 2 or not math.isfinite(t.se):
        return "indeterminate", "fewer than 2 clusters", math.nan
    if p_adjusted < alpha and clears:
        sides = "one" if sign else "two"
        return (
            "confirmed",
            f"{sides}-sided p {p_adjusted:.3g} < {alpha} after {correction} over {m}",
            math.nan,
        )
    if p_equivalence < alpha:
        why = f"equivalent within +/-{h.margin:g} (TOST p {p_equivalence:.3g} after {correction})"
        return "refuted", why, math.nan
    if t.se > 0 and ((sign > 0 and wide[1] < 0) or (sign < 0 and wide[0] > 0)):
        return "refuted", f"interval wholly {'below' if sign > 0 else 'above'} 0", math.nan
    if t.se == 0:
        return "indeterminate", "no spread between clusters: no effect size can be bounded", math.nan
    mde = float(stats.t.ppf(0.5 + confidence / 2, t.df) + stats.t.ppf(POWER, t.df)) * t.se
    return "indeterminate", f"minimum detectable effect {mde:.3g} at {POWER:.0%} power", mde
