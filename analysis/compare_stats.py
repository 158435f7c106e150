"""The statistics of `rolldeck compare` and `regress`: one family of tests from `analysis.stats`.

Every figure compared between sides A and B is one `analysis.stats.Difference` (B - A, from
`paired_difference` or `unpaired_difference`; `analysis.compare_paired` declares the design),
and all of them form ONE `Family`, Holm-adjusted across success, reward and every other
figure. A figure is resolved only by `Family.adjust()` (adjusted p < 5% and its adjusted,
simultaneous interval excludes 0); its verdict:

* UNDERPOWERED: fewer than `MIN_PAIRS` pairs (or episodes on the smaller side), or no test
  (fewer than 2 clusters on a side);
* IMPROVED / REGRESSED: resolved, in the better / worse direction (`better`); CHANGED:
  resolved, no better direction known;
* SUSPECT: not resolved, but the raw p < 5% in the worse direction;
* HELD: otherwise.

Each row carries the family-adjusted interval (clipped to the range a difference of a
bounded figure can take: +/-1 for a rate, +/-100 for a percentage reward) and the minimum
difference the family could resolve at 80% power.

The older per-episode tests (exact McNemar with Newcombe's paired interval, Fisher's exact
test, paired t with Wilcoxon, Welch's t, `holm`, `judge`) are kept below, unchanged, for the
studies (`analysis.studies`) until they move onto `analysis.stats`; compare and regress no
longer use them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

from analysis.metrics.stats import wilson_interval as wilson  # the one Wilson (NaN at n = 0)
from analysis.stats import Difference, Family, FamilyResult

ALPHA = 0.05
POWER = 0.80
MIN_PAIRS = 10
"""Below this many pairs (or episodes on the smaller side) a comparison is UNDERPOWERED."""
CORRECTION = "holm"
"""The family's multiplicity correction."""
VERDICTS = ("REGRESSED", "SUSPECT", "HELD", "IMPROVED", "CHANGED", "UNDERPOWERED")


@dataclasses.dataclass
class Comparison:
    """One figure compared between sides A and B (difference = B - A).

    Attributes:
        figure: Its name ("success_rate", "reward", "action_jerk_rms", ...).
        n: Pairs (paired) or the smaller side's episodes (unpaired).
        paired: Whether episodes were paired by scene seed.
        a: Side A's mean. b: Side B's mean. diff: b - a.
        low, high: The interval of the difference at `confidence` (compare: the family's
            adjusted level, clipped to the difference's range).
        p: The test's raw two-sided p value; p_holm: adjusted across the family.
        test: Which test gave `p`.
        mdd: Minimum detectable difference (80% power, at the interval's level).
        better: +1 if higher is better, -1 if lower is, 0 if neither is known.
        verdict: One of `VERDICTS`.
        extra: Other facts (clusters, the sign-flip or permutation p, discordant pairs).
        confidence: The level of [low, high].
        n_clusters: Top-level clusters the test used (both sides together when unpaired).
        level: The top random level the test clusters at ("episode", "agent_seed").
        resolved: `Family.adjust()`'s resolved flag.
        note: Why the test is degenerate, if it is ("no spread between clusters").
    """

    figure: str
    n: int
    paired: bool
    a: float
    b: float
    diff: float
    low: float
    high: float
    p: float
    test: str
    mdd: float
    better: int = 0
    p_holm: float = math.nan
    verdict: str = ""
    extra: dict[str, float] = dataclasses.field(default_factory=dict)
    confidence: float = 0.95
    n_clusters: int = 0
    level: str = ""
    resolved: bool = False
    note: str = ""


def from_difference(test: Difference, *, n: int, better: int = 0) -> Comparison:
    """A row of compare's table from a layer difference (B - A); `judge_family` finishes it."""
    paired = bool(test.paired)
    extra = {"clusters": float(test.n_clusters),
             ("sign-flip p" if paired else "permutation p"): test.p_permutation}  # fmt: skip
    if test.unmatched:
        extra["unmatched"] = float(test.unmatched)
    return Comparison(
        test.metric, n, paired, test.mean_second, test.mean_first, test.estimate, test.low,
        test.high, test.p, f"{'paired' if paired else 'Welch'} cluster t", math.nan,
        better=better, extra=extra, confidence=test.confidence, n_clusters=test.n_clusters,
        level=test.level, note=test.note,
    )  # fmt: skip


def _mdd(test: Difference, confidence: float) -> float:
    """(t_{df, (1 + confidence)/2} + t_{df, POWER}) x SE; NaN without spread or df."""
    se, df = test.se, test.df
    if not (math.isfinite(se) and se > 0 and math.isfinite(df) and df > 0):
        return math.nan
    return float(stats.t.ppf(0.5 + confidence / 2, df) + stats.t.ppf(POWER, df)) * se


def _clip(low: float, high: float, span: float | None) -> tuple[float, float]:
    if span is None:
        return low, high
    return (max(low, -span) if math.isfinite(low) else low,
            min(high, span) if math.isfinite(high) else high)  # fmt: skip


def judge_family(
    rows: list[Comparison],
    tests: list[Difference],
    *,
    name: str = "compare B - A",
    spans: dict[str, float] | None = None,
) -> FamilyResult:
    """Corrects `tests` as one Holm family and sets each row's interval, p and verdict.

    Args:
        rows: One row per test (`from_difference`), in the same order; changed in place.
        tests: The family's tests.
        name: The family's name.
        spans: Figure -> the largest |difference| it can take (a rate 1, a percentage
            reward 100): adjusted intervals are clipped to +/- that.

    Returns:
        The adjusted family (its size, correction and each test's adjusted figures).
    """
    result = Family(name, tuple(tests), correction=CORRECTION, alpha=ALPHA).adjust()
    for row, adjusted in zip(rows, result.tests, strict=True):
        test = adjusted.test
        row.p_holm = adjusted.p_adjusted
        row.low, row.high = _clip(adjusted.low, adjusted.high, (spans or {}).get(row.figure))
        row.confidence = adjusted.confidence
        row.resolved = adjusted.resolved
        row.mdd = _mdd(test, adjusted.confidence)
        direction = row.better * (1 if row.diff > 0 else -1 if row.diff < 0 else 0)
        if row.n < MIN_PAIRS or not math.isfinite(test.p):
            row.verdict = "UNDERPOWERED"
        elif adjusted.resolved:
            row.verdict = {1: "IMPROVED", -1: "REGRESSED", 0: "CHANGED"}[direction]
        elif test.p < ALPHA and direction < 0:
            row.verdict = "SUSPECT"
        else:
            row.verdict = "HELD"
    return result


# ------------------------------------------------------------------ older tests (studies only)


def _z(q: float) -> float:
    return float(stats.norm.ppf(q))


def paired_success(a: np.ndarray, b: np.ndarray, figure: str = "success_rate") -> Comparison:
    """Paired binary outcomes (same scene seeds): exact McNemar and Newcombe's interval."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    n = len(a)
    n11, n10 = int(np.sum(a & b)), int(np.sum(a & ~b))
    n01, n00 = int(np.sum(~a & b)), int(np.sum(~a & ~b))
    pa, pb = (n11 + n10) / n, (n11 + n01) / n
    la, ua = wilson(n11 + n10, n)
    lb, ub = wilson(n11 + n01, n)
    denom = (n11 + n10) * (n01 + n00) * (n11 + n01) * (n10 + n00)
    phi = (n11 * n00 - n10 * n01) / math.sqrt(denom) if denom else 0.0
    diff = pb - pa
    delta = math.sqrt(max(0.0, (pb - lb) ** 2 - 2 * phi * (pb - lb) * (ua - pa) + (ua - pa) ** 2))
    eps = math.sqrt(max(0.0, (ub - pb) ** 2 - 2 * phi * (ub - pb) * (pa - la) + (pa - la) ** 2))
    discordant = n10 + n01
    p = float(stats.binomtest(n01, discordant, 0.5).pvalue) if discordant else 1.0
    psi = max(discordant, 1) / n  # discordance rate (at least one pair's worth)
    mdd = (_z(1 - ALPHA / 2) + _z(POWER)) * math.sqrt(psi / n)
    return Comparison(figure, n, True, pa, pb, diff, diff - delta, diff + eps, p, "exact McNemar", mdd,
                      extra={"A only": n10, "B only": n01, "both": n11, "neither": n00})  # fmt: skip


def unpaired_success(a: np.ndarray, b: np.ndarray, figure: str = "success_rate") -> Comparison:
    """Independent binary outcomes: Fisher's exact test and Newcombe's hybrid score interval."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    na, nb, ka, kb = len(a), len(b), int(a.sum()), int(b.sum())
    pa, pb = ka / na, kb / nb
    la, ua = wilson(ka, na)
    lb, ub = wilson(kb, nb)
    diff = pb - pa
    low = diff - math.sqrt((pb - lb) ** 2 + (ua - pa) ** 2)
    high = diff + math.sqrt((ub - pb) ** 2 + (pa - la) ** 2)
    p = float(stats.fisher_exact([[ka, na - ka], [kb, nb - kb]]).pvalue)
    pbar = (ka + kb) / (na + nb)
    mdd = (_z(1 - ALPHA / 2) + _z(POWER)) * math.sqrt(max(pbar * (1 - pbar), 0.25 / min(na, nb)) * (1 / na + 1 / nb))
    return Comparison(figure, min(na, nb), False, pa, pb, diff, low, high, p, "Fisher exact", mdd)


def paired_values(a: np.ndarray, b: np.ndarray, figure: str) -> Comparison:
    """Paired numbers: t interval on the mean difference, Wilcoxon signed-rank beside it."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = b - a
    n = len(d)
    sd = float(d.std(ddof=1)) if n > 1 else math.nan
    if n > 1 and sd > 0:
        t = stats.ttest_rel(b, a)
        ci = t.confidence_interval(1 - ALPHA)
        low, high, p = float(ci.low), float(ci.high), float(t.pvalue)
        wilcoxon = float(stats.wilcoxon(d).pvalue) if np.any(d != 0) else 1.0
    else:  # identical differences: no spread to test against
        low = high = float(d.mean()) if n else math.nan
        p, wilcoxon = (1.0 if n and d.mean() == 0 else 0.0 if n > 1 else math.nan), math.nan
    mdd = (_z(1 - ALPHA / 2) + _z(POWER)) * (sd if math.isfinite(sd) else math.nan) / math.sqrt(max(n, 1))
    return Comparison(figure, n, True, float(a.mean()), float(b.mean()), float(d.mean()), low, high, p,
                      "paired t", mdd, extra={"wilcoxon p": wilcoxon})  # fmt: skip


def unpaired_values(a: np.ndarray, b: np.ndarray, figure: str) -> Comparison:
    """Independent numbers: Welch's t interval and test."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = float(b.mean() - a.mean())
    if len(a) > 1 and len(b) > 1 and (a.std() > 0 or b.std() > 0):
        t = stats.ttest_ind(b, a, equal_var=False)
        ci = t.confidence_interval(1 - ALPHA)
        low, high, p = float(ci.low), float(ci.high), float(t.pvalue)
    else:
        low = high = diff
        p = 1.0 if diff == 0 else math.nan
    sd = math.sqrt((a.var(ddof=1) if len(a) > 1 else 0) / len(a) + (b.var(ddof=1) if len(b) > 1 else 0) / len(b))
    mdd = (_z(1 - ALPHA / 2) + _z(POWER)) * sd
    return Comparison(figure, min(len(a), len(b)), False, float(a.mean()), float(b.mean()), diff, low, high, p,
                      "Welch t", mdd)  # fmt: skip


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjustment of p values (NaN stays NaN and is not counted)."""
    finite = [(v, i) for i, v in enumerate(p) if math.isfinite(v)]
    out = [math.nan] * len(p)
    running, m = 0.0, len(finite)
    for rank, (v, i) in enumerate(sorted(finite)):
        running = max(running, min(1.0, (m - rank) * v))
        out[i] = running
    return out


def judge(rows: list[Comparison]) -> list[Comparison]:
    """Holm-adjusts the p values across `rows` and sets each verdict:
    UNDERPOWERED (fewer than `MIN_PAIRS` episodes), REGRESSED / IMPROVED (adjusted p < 5% in
    the worse / better direction), CHANGED (significant, no known better direction), SUSPECT
    (worse direction significant only before the adjustment), HELD (otherwise)."""
    for row, adjusted in zip(rows, holm([r.p for r in rows]), strict=True):
        row.p_holm = adjusted
        direction = row.better * (1 if row.diff > 0 else -1 if row.diff < 0 else 0)
        if row.n < MIN_PAIRS:
            row.verdict = "UNDERPOWERED"
        elif math.isfinite(adjusted) and adjusted < ALPHA:
            row.verdict = {1: "IMPROVED", -1: "REGRESSED", 0: "CHANGED"}[direction]
        elif math.isfinite(row.p) and row.p < ALPHA and direction < 0:
            row.verdict = "SUSPECT"
        else:
            row.verdict = "HELD"
    return rows
