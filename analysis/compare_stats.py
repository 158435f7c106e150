"""The statistics of `rolldeck compare`: paired by scene seed where it can, unpaired where not.

rolldeck evaluates policies on the same scene seeds, so two runs' episodes pair up: success
is compared with the exact McNemar test and Newcombe's paired score interval (1998, method
10), every per-episode number with a paired t interval (and the Wilcoxon signed-rank test
beside it). Unpaired sides fall back to Fisher's exact test with Newcombe's independent
interval, and Welch's t. P values are Holm-adjusted across the figures compared; each
figure gets the minimum difference its sample size can detect (80% power, two-sided 5%)
and a verdict.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

ALPHA = 0.05
POWER = 0.80
MIN_PAIRS = 10
"""Below this many episodes per side a comparison is UNDERPOWERED whatever it shows."""
VERDICTS = ("REGRESSED", "SUSPECT", "HELD", "IMPROVED", "CHANGED", "UNDERPOWERED")


@dataclasses.dataclass
class Comparison:
    """One figure compared between sides A and B (difference = B - A).

    Attributes:
        figure: Its name ("success_rate", "reward", "episode/action_jerk_rms", ...).
        n: Pairs (paired) or the smaller side's episodes (unpaired).
        paired: Whether episodes were paired by scene seed.
        a: Side A's mean. b: Side B's mean. diff: b - a.
        low, high: 95% interval of the difference.
        p: The test's two-sided p value; p_holm: adjusted across the figures compared.
        test: Which test gave `p`.
        mdd: Minimum detectable difference (80% power, two-sided 5%).
        better: +1 if higher is better, -1 if lower is, 0 if neither is known.
        verdict: One of `VERDICTS` (set by `judge`).
        extra: Other facts (discordant pairs, Wilcoxon p).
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


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (clamped to [0, 1]; (0, 1) for n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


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
