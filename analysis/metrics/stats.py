"""Policy-level statistics: success rates, rewards, and their intervals per run and per group.

Pure functions. Decisions:

* One run is one agent. Within a run the unit is the episode and episodes are the top (only)
  random level: a success rate gets Wilson's score interval (`wilson_interval`, rolldeck's one
  Wilson implementation), a mean reward the t interval on episodes (`analysis.stats`).
* A group of runs that differ in seeds alone (a "seed table") is one config played by
  several agents: the unit is still the episode, but the top random level is the agent seed,
  so its intervals cluster at the agent (run) level (`analysis.stats.estimate_mean`,
  cluster-robust t on runs - 1 df). Pooling every episode into one Wilson interval would treat
  agents as if they did not differ.
* Bounded figures stay bounded: a rate's interval lies in [0, 1] and a reward's in its task's
  documented range (`REWARD_RANGES`), built on the logit scale; a range is used only when
  every value lies inside it (a reward outside it is noted, and its interval is unbounded).
* Across seeds (agents), spread is the **sample** standard deviation (ddof = 1); with one
  seed it is NaN (undefined), never 0. NaN values are dropped before any statistic.

`analysis.stats` (and scipy) are imported inside the functions that need them: evaluation
workers import this module without paying for them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from analysis.stats import Estimate

Z95 = 1.959963984540054
SUCCESS_BOUNDS: tuple[float, float] = (0.0, 1.0)
"""A success rate's range."""
REWARD_RANGES: dict[str, tuple[float, float]] = {
    "act": (0.0, 100.0),
    "pour": (0.0, 100.0),
    "pour-hard": (0.0, 100.0),
    "push": (0.0, 100.0),
}
"""Task -> documented range of its episode reward: every registered task's `Evaluation.reward`
is "in [0, 100]" (`pipelines.sim.task`; pour and pour-hard: % of the 12 spheres in the
target, push: 100 x score in [0, 1], act: 100 x success or progress; `EpisodeSummary.reward`
in `recorder/records.py`). Tasks not listed get unbounded reward intervals."""
RUN_DESIGN_TEXT = "unit: episode; random levels: episode (top)"
"""How a run's intervals treat its episodes (one run = one agent)."""


def wilson_interval(successes: int, n: int, *, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (rolldeck's only implementation).

    Args:
        successes: Number of successes (0..n).
        n: Number of trials.
        z: Normal quantile (1.96 for 95%).

    Returns:
        (low, high) with 0 <= low <= successes / n <= high <= 1; (NaN, NaN) when n == 0.
        Rounding can put the textbook formula's bounds a hair past the proportion (its
        upper bound at k = n is 0.9999999999999999 for n = 10, 13, 25, ...), so the bounds
        are clamped to the proportion and to [0, 1].

    Raises:
        ValueError: `successes` is outside [0, n].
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


def reward_bounds(tasks: Iterable[str | None]) -> tuple[float, float] | None:
    """The documented reward range shared by every task in `tasks` (None if any lacks one,
    they differ, or there is no task)."""
    ranges = {REWARD_RANGES.get(str(t)) if t is not None else None for t in tasks}
    if len(ranges) != 1:
        return None
    return next(iter(ranges))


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
    """Student-t confidence interval of the mean of the finite values (unbounded)."""
    from scipy import stats as _stats  # lazily: workers that never need it skip ~0.3 s

    x = _finite(values)
    if x.size < 2:
        return float("nan"), float("nan")
    half = (
        float(_stats.t.ppf(0.5 + level / 2, x.size - 1)) * float(x.std(ddof=1)) / math.sqrt(x.size)
    )
    return float(x.mean()) - half, float(x.mean()) + half


def usable_bounds(
    values: Sequence[float], bounds: tuple[float, float] | None
) -> tuple[tuple[float, float] | None, str]:
    """(`bounds` if every finite value lies inside them, else None; a note saying why not)."""
    if bounds is None:
        return None, ""
    x = _finite(values)
    outside = x[(x < bounds[0]) | (x > bounds[1])]
    if outside.size:
        return None, (
            f"a value ({float(outside[0]):.6g}) lies outside the documented range "
            f"[{bounds[0]:g}, {bounds[1]:g}]: interval not bounded"
        )
    return bounds, ""


def _estimate(
    metric: str,
    rows: list[dict[str, Any]],
    levels: tuple[str, ...],
    bounds: tuple[float, float] | None,
) -> Estimate:
    """`estimate_mean` of rows {"value", <level>...} under the design of `levels` (unit last)."""
    from analysis.stats import Design, Observations, estimate_mean

    design = Design(levels=levels, unit=levels[-1])
    values = np.array([r["value"] for r in rows], np.float64)
    labels = {k: np.array([r[k] for r in rows], np.int64) for k in levels}
    return estimate_mean(Observations(values, labels, metric), design, bounds=bounds)


def episode_estimate(
    values: Sequence[float], *, bounds: tuple[float, float] | None = None, metric: str = "reward"
) -> Estimate:
    """The mean of one run's per-episode values, episodes as the top level (one run = one agent).

    Unbounded, this is Student's t interval on the episodes (`t_interval`); with `bounds`, the
    same on the logit scale, inside them.
    """
    rows = [{"value": float(v), "episode": i} for i, v in enumerate(_finite(values))]
    return _estimate(metric, rows, ("episode",), bounds)


def policy_summary(
    successes: Sequence[bool],
    rewards: Sequence[float],
    *,
    reward_range: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Success rate and mean reward over the episodes of one run (one agent).

    Args:
        successes: Each episode's success.
        rewards: Each episode's reward.
        reward_range: The task's documented reward range (`reward_bounds`); None: unbounded.

    Returns:
        `episodes`, `successes`, `success_rate`, `success_ci95` (Wilson), `mean_reward`,
        `reward_std` (across episodes), `reward_ci95` (t on episodes, inside `reward_range`
        when every reward is), `reward_bounds` (the range used, or None), `reward_note` (why
        not, or ""), and `design` (`RUN_DESIGN_TEXT`).
    """
    n = len(successes)
    k = int(sum(bool(s) for s in successes))
    mean, std = mean_std(rewards)
    bounds, note = usable_bounds(rewards, reward_range)
    reward = episode_estimate(rewards, bounds=bounds)
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "success_ci95": list(wilson_interval(k, n)),
        "mean_reward": mean,
        "reward_std": std,
        "reward_ci95": [reward.low, reward.high],
        "reward_bounds": list(bounds) if bounds else None,
        "reward_note": note,
        "design": RUN_DESIGN_TEXT,
    }


def seed_design_text(n_runs: int, *, reward_per_run: bool = False) -> str:
    """The design of a seed table's intervals, in words (`reward_per_run`: the reward's unit
    is the run, from run means)."""
    runs = f"{n_runs} run{'' if n_runs == 1 else 's'}"
    text = f"unit: episode; random levels: agent seed ({runs}, top), episode"
    return text + ("; reward: unit agent seed (run means)" if reward_per_run else "")


def seed_table(
    per_seed: Sequence[dict[str, Any]],
    *,
    outcomes: Sequence[tuple[Sequence[bool], Sequence[float]]] | None = None,
    reward_range: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """The study's table form over several seeds (agents) of one config.

    Intervals cluster at the agent seed (each run is one cluster, its episodes the units):
    `analysis.stats.estimate_mean`, cluster-robust t on runs - 1 df, on the logit scale inside
    the bounds. With one run there is no interval (NaN, noted): the run's own interval treats
    its episodes as the top level.

    Args:
        per_seed: One `policy_summary` per seed.
        outcomes: Per seed, (successes, rewards) of its episodes, in `per_seed`'s order. When
            None, successes are rebuilt from the summaries' counts (exactly) and the reward's
            unit is the run (its mean reward: the mean of run means, t on runs - 1 df).
        reward_range: The task's documented reward range; None: unbounded.

    Returns:
        `seeds`, `success_mean`, `success_std`, `reward_mean`, `reward_std` (across seeds,
        ddof 1), `success_estimate` and `reward_estimate` (pooled over the units), their
        `success_interval` and `reward_interval` (95%; no `*_ci95`: the pooled Wilson and the
        t on run means are gone), `design` (`seed_design_text`) and `intervals` (each
        estimate as JSON: level, unit, method, clusters, units, bounds, note).
    """
    rates = [s["success_rate"] for s in per_seed]
    rewards = [s["mean_reward"] for s in per_seed]
    sm, ss = mean_std(rates)
    rm, rs = mean_std(rewards)
    success_rows: list[dict[str, Any]] = []
    reward_rows: list[dict[str, Any]] = []
    if outcomes is not None:
        if len(outcomes) != len(per_seed):
            raise ValueError(f"outcomes has {len(outcomes)} runs, per_seed {len(per_seed)}")
        for i, (succ, rew) in enumerate(outcomes):
            success_rows += [{"value": float(bool(s)), "agent_seed": i, "episode": j}
                             for j, s in enumerate(succ)]  # fmt: skip
            reward_rows += [{"value": float(r), "agent_seed": i, "episode": j}
                            for j, r in enumerate(rew) if r is not None]  # fmt: skip
        reward_levels: tuple[str, ...] = ("agent_seed", "episode")
    else:
        for i, s in enumerate(per_seed):
            k, n = int(s["successes"]), int(s["episodes"])
            success_rows += [{"value": float(j < k), "agent_seed": i, "episode": j} for j in range(n)]
            reward_rows.append({"value": _num(s["mean_reward"]), "agent_seed": i})
        reward_levels = ("agent_seed",)
    success = _estimate("success", success_rows, ("agent_seed", "episode"), SUCCESS_BOUNDS)
    bounds, note = usable_bounds([r["value"] for r in reward_rows], reward_range)
    reward = _estimate("reward", reward_rows, reward_levels, bounds)
    reward_json = reward.to_json()
    if note:
        reward_json["note"] = "; ".join(x for x in (reward_json.get("note"), note) if x)
    return {
        "seeds": len(per_seed),
        "success_mean": sm,
        "success_std": ss,
        "reward_mean": rm,
        "reward_std": rs,
        "success_estimate": success.estimate,
        "success_interval": [success.low, success.high],
        "reward_estimate": reward.estimate,
        "reward_interval": [reward.low, reward.high],
        "design": seed_design_text(len(per_seed), reward_per_run=outcomes is None),
        "intervals": {"success": success.to_json(), "reward": reward_json},
    }


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else math.nan
