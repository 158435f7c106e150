"""Policy-level statistics: success rates, means across seeds, confidence intervals.

Pure functions. Decisions:

* Across seeds (agents), spread is the **sample** standard deviation (ddof = 1); with one
  seed it is NaN (undefined), never 0.
* A success rate's 95% interval is Wilson's score interval on the pooled episodes.
* A mean's 95% interval is Student's t on the values given (NaN with fewer than two).
* NaN values are dropped before any statistic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, *, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Args:
        successes: Number of successes (0..n).
        n: Number of trials.
        z: Normal quantile (1.96 for 95%).

    Returns:
        (low, high) with 0 <= low <= successes / n <= high <= 1; (NaN, NaN) when n == 0.
        Rounding can put the textbook formula's bounds a hair past the proportion (its
        upper bound at k = n is 0.9999999999999999 for n = 10, 13, 25, ...), so the bounds
        are clamped to the proportion and to [0, 1].
    """
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n={n}], got {successes}")
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = min(p, max(0.0, centre - half))
    high = max(p, min(1.0, centre + half))
    return low, high


def _finite(values: Sequence[float]) -> np.ndarray:
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    return x[np.isfinite(x)]


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """(mean, sample std) of the finite values; NaN std with fewer than two."""
    x = _finite(values)
    if x.size == 0:
        return float("nan"), float("nan")
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else float("nan")


def t_interval(values: Sequence[float], *, level: float = 0.95) -> tuple[float, float]:
    """Student-t confidence interval of the mean of the finite values."""
    from scipy import stats as _stats  # lazily: workers that never need it skip ~0.3 s

    x = _finite(values)
    if x.size < 2:
        return float("nan"), float("nan")
    half = (
        float(_stats.t.ppf(0.5 + level / 2, x.size - 1)) * float(x.std(ddof=1)) / math.sqrt(x.size)
    )
    return float(x.mean()) - half, float(x.mean()) + half


def policy_summary(successes: Sequence[bool], rewards: Sequence[float]) -> dict[str, Any]:
    """Success rate and mean reward over the episodes of one run (one agent).

    Returns:
        `episodes`, `successes`, `success_rate`, `success_ci95` (Wilson), `mean_reward`,
        `reward_std` (across episodes), `reward_ci95` (t).
    """
    n = len(successes)
    k = int(sum(bool(s) for s in successes))
    mean, std = mean_std(rewards)
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "success_ci95": list(wilson_interval(k, n)),
        "mean_reward": mean,
        "reward_std": std,
        "reward_ci95": list(t_interval(rewards)),
    }


def seed_table(per_seed: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The study's table form over several seeds (agents).

    Args:
        per_seed: One `policy_summary` per seed.

    Returns:
        `seeds`, `success_mean`, `success_std`, `reward_mean`, `reward_std` (across seeds),
        and `success_ci95`, the Wilson interval of all episodes pooled.
    """
    rates = [s["success_rate"] for s in per_seed]
    rewards = [s["mean_reward"] for s in per_seed]
    sm, ss = mean_std(rates)
    rm, rs = mean_std(rewards)
    k = sum(int(s["successes"]) for s in per_seed)
    n = sum(int(s["episodes"]) for s in per_seed)
    return {
        "seeds": len(per_seed),
        "success_mean": sm,
        "success_std": ss,
        "reward_mean": rm,
        "reward_std": rs,
        "success_ci95": list(wilson_interval(k, n)),
    }
