"""Families of tests and their multiplicity control (Holm by default, or Benjamini–Hochberg).

A table's comparisons form one `Family`. `Family.adjust` adjusts the two-sided p values (as
statsmodels' `multipletests` does) and widens each interval to match:

* "holm" (family-wise error): intervals at 1 - alpha/m, Bonferroni's simultaneous level,
  which Holm's step-down cannot make narrower; a row Holm rejects whose Bonferroni interval
  still holds 0 is therefore not resolved (conservative, never contradictory).
* "fdr_bh" (false discovery rate): intervals at 1 - alpha * R/m with R the rows BH rejects
  (at least 1), the false-coverage-rate intervals of Benjamini & Yekutieli (2005).

A row is *resolved* only when its adjusted p < alpha and its adjusted interval excludes 0.
The family size m counts every test; a test without a p (fewer than 2 clusters) enters the
adjustment as p = 1, so dropping an untestable row never loosens the others.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from analysis.stats import intervals as iv
from analysis.stats.errors import StatsError
from analysis.stats.results import Difference, json_value

CORRECTIONS: tuple[str, ...] = ("holm", "fdr_bh")
"""Multiplicity corrections, by their names in statsmodels' `multipletests`."""


def check_correction(correction: str, alpha: float) -> None:
    """Raises StatsError naming an unknown correction or an alpha outside (0, 1)."""
    if correction not in CORRECTIONS:
        raise StatsError(f"correction {correction!r} is not one of {CORRECTIONS}")
    if not 0 < alpha < 1:
        raise StatsError(f"alpha must be in (0, 1), got {alpha}")


def adjust_p(p: Sequence[float], correction: str = "holm", alpha: float = 0.05) -> np.ndarray:
    """(m,) adjusted p values; a NaN p counts as 1 in the family and stays NaN.

    The same numbers as statsmodels' `multipletests(p, method=correction)[1]` (the tests
    check it), computed here because its Holm path runs a full `gc.collect()` per call
    (about 50 ms in a bench process, more in a large report process).

    Args:
        p: (m,) raw p values.
        correction: One of `CORRECTIONS`.
        alpha: The family's level (checked; the adjusted p values do not depend on it).
    """
    check_correction(correction, alpha)
    raw = np.asarray(p, dtype=np.float64)
    m = raw.size
    if m == 0:
        return raw
    filled = np.where(np.isfinite(raw), raw, 1.0)
    order = np.argsort(filled, kind="mergesort")
    ranked = filled[order]
    if correction == "holm":
        steps = np.maximum.accumulate(ranked * np.arange(m, 0, -1))
    else:
        steps = np.minimum.accumulate((ranked * m / np.arange(1, m + 1))[::-1])[::-1]
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(steps, 1.0)
    return np.where(np.isfinite(raw), adjusted, np.nan)


def adjusted_confidence(
    p_adjusted: np.ndarray, correction: str, alpha: float, *, sides: int = 2
) -> float:
    """The confidence level of a family's adjusted intervals (see the module doc).

    Args:
        p_adjusted: (m,) the family's adjusted p values.
        correction: One of `CORRECTIONS`.
        alpha: The family's level.
        sides: 2 for two-sided intervals; 1 for one-sided bounds (returned as the two-sided
            level whose one end is that bound).
    """
    m = max(int(p_adjusted.size), 1)
    rejected = int(np.sum(np.nan_to_num(p_adjusted, nan=1.0) < alpha))
    level = alpha / m if correction == "holm" else alpha * max(rejected, 1) / m
    return 1 - level * (2 / sides)


def interval_at(test: Difference, confidence: float) -> tuple[float, float]:
    """`test`'s interval recomputed at another confidence level, by its own method.

    The t interval from its SE and df; a bootstrap interval from its stored draws (and BCa
    constants); NaN where the test has no interval.
    """
    if not math.isfinite(test.low):
        return math.nan, math.nan
    if test.se == 0:
        return test.low, test.high
    if test.method == "cluster_t":
        return iv.t_interval(test.estimate, test.se, test.df, confidence)
    if test.draws is None:
        return test.low, test.high
    return iv.bootstrap_interval(test.draws, confidence, test.bca)


def excludes_zero(low: float, high: float) -> bool:
    """Whether the interval [low, high] lies wholly on one side of 0 (False when NaN)."""
    return bool(low > 0 or high < 0)


@dataclasses.dataclass(frozen=True)
class AdjustedTest:
    """One test of a family after the correction.

    Attributes:
        test: The test.
        p_adjusted: Its adjusted p (NaN when it had none).
        low: Lower end of the adjusted interval.
        high: Upper end of the adjusted interval.
        confidence: The adjusted interval's level.
        resolved: Adjusted p < alpha and the adjusted interval excludes 0.
    """

    test: Difference
    p_adjusted: float
    low: float
    high: float
    confidence: float
    resolved: bool

    def to_json(self) -> dict[str, Any]:
        """The test's JSON with the adjusted figures under "adjusted"."""
        adjusted = {
            "p": self.p_adjusted,
            "low": self.low,
            "high": self.high,
            "confidence": self.confidence,
            "resolved": self.resolved,
        }
        return {**self.test.to_json(), "adjusted": json_value(adjusted)}


@dataclasses.dataclass(frozen=True)
class FamilyResult:
    """A family after its correction.

    Attributes:
        name: The family's name.
        correction: "holm" or "fdr_bh".
        alpha: The family's level.
        size: m, the number of tests corrected for.
        tests: Each test with its adjusted figures, in the family's order.
    """

    name: str
    correction: str
    alpha: float
    size: int
    tests: tuple[AdjustedTest, ...]

    @property
    def resolved(self) -> list[str]:
        """Names of the resolved tests."""
        return [t.test.name for t in self.tests if t.resolved]

    def to_json(self) -> dict[str, Any]:
        """The family as a JSON object."""
        return {
            "name": self.name,
            "correction": self.correction,
            "alpha": self.alpha,
            "size": self.size,
            "tests": [t.to_json() for t in self.tests],
        }


@dataclasses.dataclass(frozen=True)
class Family:
    """A named family of tests corrected together (a whole table's comparisons).

    Attributes:
        name: The family's name ("table 2: encoders").
        tests: Its tests; their names ("a - b: success") must be distinct.
        correction: One of `CORRECTIONS`.
        alpha: The family's level.
    """

    name: str
    tests: tuple[Difference, ...]
    correction: str = "holm"
    alpha: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "tests", tuple(self.tests))
        check_correction(self.correction, self.alpha)
        names = [t.name for t in self.tests]
        for name in names:
            if names.count(name) > 1:
                raise StatsError(f"family {self.name!r} holds {name!r} twice")

    @property
    def size(self) -> int:
        """m, the number of tests."""
        return len(self.tests)

    def adjust(self) -> FamilyResult:
        """The family with adjusted p values and intervals (see the module doc)."""
        p_adj = adjust_p([t.p for t in self.tests], self.correction, self.alpha)
        confidence = adjusted_confidence(p_adj, self.correction, self.alpha)
        rows = []
        for test, p in zip(self.tests, p_adj, strict=True):
            low, high = interval_at(test, confidence)
            ok = bool(math.isfinite(p) and p < self.alpha and excludes_zero(low, high))
            rows.append(AdjustedTest(test, float(p), low, high, confidence, ok))
        return FamilyResult(self.name, self.correction, self.alpha, self.size, tuple(rows))
