"""The typed results every statistic returns, each with `to_json()` for metrics.json.

Non-finite numbers (an interval with fewer than two clusters) are written as JSON null.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from analysis.formatting import json_safe

METHODS: tuple[str, ...] = ("cluster_t", "percentile", "bca", "gee")
"""Interval methods: the cluster-robust t interval (default), the top-level cluster
bootstrap's percentile and BCa intervals, and statsmodels GEE (estimates only)."""


json_value = json_safe
"""`value` as plain JSON (`analysis.formatting.json_safe`): floats finite or None, tuples as
lists, numpy scalars unboxed."""


def _to_json(result: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for field in dataclasses.fields(result):
        if field.metadata.get("json", True):
            out[field.name] = json_value(getattr(result, field.name))
    return out


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The mean of one metric with its interval, clustered at the design's top level.

    Attributes:
        metric: The metric's name.
        estimate: The mean over units (each top cluster weighs as many units as it holds).
        low: Lower end of the interval (NaN with fewer than 2 clusters).
        high: Upper end of the interval.
        p: Two-sided p of the mean against the `null` asked for (NaN when none was).
        se: Cluster-robust standard error of the mean.
        df: Degrees of freedom of the t quantile (n_clusters - 1).
        n_clusters: Top clusters with at least one finite value.
        n_units: Units (after averaging finer observations into them).
        level: The top random level the interval clusters or resamples at.
        unit: The unit of analysis.
        method: One of `METHODS`.
        confidence: The interval's coverage (0.95).
        bounds: (lo, hi) the metric lies in, or None.
        note: Why the interval is degenerate, if it is ("" otherwise).
    """

    metric: str
    estimate: float
    low: float
    high: float
    p: float
    se: float
    df: float
    n_clusters: int
    n_units: int
    level: str
    unit: str
    method: str
    confidence: float
    bounds: tuple[float, float] | None = None
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        """The estimate as a JSON object (non-finite numbers as null)."""
        return _to_json(self)


@dataclasses.dataclass(frozen=True)
class Difference:
    """A difference of means between two arms (first - second) with interval and test.

    Attributes:
        compare: The arms compared, "first - second" ("a - b").
        metric: The metric's name.
        estimate: Mean of the first arm minus mean of the second.
        low: Lower end of the interval (NaN with fewer than 2 clusters).
        high: Upper end of the interval.
        p: Two-sided p of "no difference" that verdicts use: the method's p (`p_t` for
            "cluster_t"), or the larger of it and the cluster-level `p_permutation` where
            the t test does not stand alone (`differences.needs_permutation`: no spread,
            3 clusters or fewer, or few clusters of few units each). There a verdict
            needs both tests to agree: no "resolved" on 2 or 3 clusters or from a zero
            spread alone, and on single binary episodes as strict as exact McNemar.
        se: Cluster-robust standard error of the difference.
        df: Degrees of freedom (n_clusters - 1 paired; Welch–Satterthwaite unpaired).
        n_clusters: Top clusters used (paired: clusters holding a matched pair; unpaired:
            both arms' clusters together).
        n_units: Matched pairs (paired) or both arms' units (unpaired).
        level: The top random level the interval and tests cluster or resample at.
        unit: The unit of analysis (paired: the pairing label).
        method: One of `METHODS` but "gee".
        confidence: The interval's coverage (0.95).
        paired: Whether the arms were paired within top clusters.
        mean_first: The first arm's mean (over matched pairs when paired).
        mean_second: The second arm's mean.
        p_permutation: Two-sided p of the cluster-level sign-flip (paired) or
            label-permutation (unpaired) test.
        p_t: The cluster t test's own two-sided p (t on `se` with `df`).
        unmatched: Paired: pairing keys seen in only one arm (dropped).
        note: Why the interval is degenerate, if it is.
        draws: (B,) bootstrap draws of the difference (bootstrap methods; not in JSON).
        bca: (z0, acceleration) of a BCa interval (not in JSON).
    """

    compare: str
    metric: str
    estimate: float
    low: float
    high: float
    p: float
    se: float
    df: float
    n_clusters: int
    n_units: int
    level: str
    unit: str
    method: str
    confidence: float
    paired: bool
    mean_first: float
    mean_second: float
    p_permutation: float = math.nan
    p_t: float = math.nan
    unmatched: int = 0
    note: str = ""
    draws: np.ndarray | None = dataclasses.field(
        default=None, repr=False, compare=False, metadata={"json": False}
    )
    bca: tuple[float, float] | None = dataclasses.field(
        default=None, repr=False, compare=False, metadata={"json": False}
    )

    @property
    def name(self) -> str:
        """The test's name in a family: "<compare>: <metric>"."""
        return f"{self.compare}: {self.metric}"

    def to_json(self) -> dict[str, Any]:
        """The difference as a JSON object (non-finite numbers as null, draws left out)."""
        return {"name": self.name, **_to_json(self)}
