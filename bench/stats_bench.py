"""Simulation study of `analysis.stats`: coverage and false positives, old method vs new.

Run: `.venv/bin/python bench/stats_bench.py [--reps 300] [--workers 2] [--seed 0]`.

Synthetic episodes with known truth. Each top cluster (an agent seed) plays 4 episodes of
5 items. An item's latent z = agent + episode + noise, total variance 1: the agent effect
has variance 0.1, and ICC (0.1, 0.3, 0.5) is the within-episode correlation of items,
agent effect aside (episode variance 0.9 ICC, noise 0.9 (1 - ICC)). A binary item
("success") is z < Phi^-1(0.3), so its true rate is 0.3; a continuous one ("reward") is
100 Phi(z + 0.5), bounded in [0, 100], true mean 100 Phi(0.5 / sqrt 2). 12, 30 and 100
clusters.

* Means: coverage of the true mean by the 95% interval: OLD (`analysis.metrics.stats`:
  Wilson on the pooled items for a rate, t on the items for a reward) against the NEW
  cluster-robust t (logit scale, inside the bounds), cluster percentile and BCa bootstrap.
* Differences under a true null (two arms of the same distribution): paired arms share
  agent seed and scene (half of each effect shared, half arm-specific; items pair by
  episode and index); unpaired arms have their own clusters. OLD: `analysis.compare_stats`
  on the items (McNemar / Newcombe and paired t; Fisher / Newcombe and Welch). NEW:
  `paired_difference` / `unpaired_difference` at the cluster level. Printed: coverage of 0
  and the rate of "resolved" verdicts (p < 5% and interval excluding 0; NEW through
  `Family.adjust`, a family of one), for the t default, the percentile bootstrap with the
  cluster sign-flip / permutation p, and that p alone.

Monte Carlo error of a coverage near 0.95 is about sqrt(0.05 * 0.95 / reps) (0.013 at
300 reps). Bootstraps use 1,000 draws, permutation tests 2,000. Also prints the new
interval beside statsmodels GEE's cluster-robust interval on one simulated data set.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from analysis import compare_stats  # noqa: E402
from analysis.metrics import stats as old_stats  # noqa: E402
from analysis.stats import (  # noqa: E402
    Design,
    Family,
    Observations,
    estimate_mean,
    paired_difference,
    unpaired_difference,
)

EPISODES, ITEMS = 4, 5
AGENT_VAR = 0.1
RATE = 0.3
SHIFT = 0.5
ICCS = (0.1, 0.3, 0.5)
CLUSTERS = (12, 30, 100)
METRICS = ("success", "reward")
N_BOOT, N_PERM = 1000, 2000
DESIGN = Design(levels=("agent_seed", "episode", "item"), unit="item")
PAIRED = Design(levels=("agent_seed", "episode", "item"), unit="item", paired_on="scene_seed")


def truth(metric: str) -> float:
    """The true mean of a metric."""
    return RATE if metric == "success" else 100 * float(stats.norm.cdf(SHIFT / math.sqrt(2)))


def bounds(metric: str) -> tuple[float, float]:
    return (0.0, 1.0) if metric == "success" else (0.0, 100.0)


def latent(
    rng: np.random.Generator,
    g: int,
    icc: float,
    shared: tuple[np.ndarray, np.ndarray] | None = None,
    share: float = 0.0,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """(G * E * I,) latents and the (agent, episode) effects; `share` of the agent and
    episode variance comes from `shared` (the other arm's effects)."""
    agent = rng.normal(0, math.sqrt(AGENT_VAR), g)
    episode = rng.normal(0, math.sqrt(0.9 * icc), (g, EPISODES))
    if shared is not None:
        agent = math.sqrt(share) * shared[0] + math.sqrt(1 - share) * agent
        episode = math.sqrt(share) * shared[1] + math.sqrt(1 - share) * episode
    noise = rng.normal(0, math.sqrt(0.9 * (1 - icc)), (g, EPISODES, ITEMS))
    z = agent[:, None, None] + episode[:, :, None] + noise  # (G, E, I)
    return z.reshape(-1), (agent, episode)


def values(z: np.ndarray, metric: str) -> np.ndarray:
    if metric == "success":
        return (z < stats.norm.ppf(RATE)).astype(np.float64)
    return 100 * stats.norm.cdf(z + SHIFT)


def observations(y: np.ndarray, g: int, metric: str) -> Observations:
    c = np.repeat(np.arange(g), EPISODES * ITEMS)
    e = np.tile(np.repeat(np.arange(EPISODES), ITEMS), g)
    i = np.tile(np.arange(ITEMS), g * EPISODES)
    return Observations(
        y, {"agent_seed": c, "episode": e, "item": i, "scene_seed": c * EPISODES + e}, metric
    )


def covers(low: float, high: float, target: float) -> bool:
    return bool(low <= target <= high)


def resolved(p: float, low: float, high: float) -> bool:
    return bool(p < 0.05 and (low > 0 or high < 0))


def mean_case(args: tuple[str, float, int, int, int]) -> dict[str, float]:
    """Coverage of the mean over `reps` data sets of one scenario."""
    metric, icc, g, reps, seed = args
    rng = np.random.default_rng(seed)
    target, lim = truth(metric), bounds(metric)
    hits = np.zeros(4)
    for r in range(reps):
        y = values(latent(rng, g, icc)[0], metric)
        if metric == "success":
            old = old_stats.wilson_interval(int(y.sum()), y.size)
        else:
            old = old_stats.t_interval(list(y))
        obs = observations(y, g, metric)
        new = [
            estimate_mean(obs, DESIGN, method=m, bounds=lim, n_boot=N_BOOT, seed=r)
            for m in ("cluster_t", "percentile", "bca")
        ]
        hits += [covers(*old, target), *(covers(e.low, e.high, target) for e in new)]
    return dict(zip(("old", "t", "pct", "bca"), hits / reps, strict=True))


def diff_case(args: tuple[str, bool, float, int, int, int]) -> dict[str, float]:
    """Coverage of 0 and resolved rates under a true null over `reps` data sets."""
    metric, paired, icc, g, reps, seed = args
    rng = np.random.default_rng(seed)
    cover = np.zeros(3)
    fp = np.zeros(4)
    for r in range(reps):
        za, effects = latent(rng, g, icc)
        zb = latent(rng, g, icc, effects, 0.5)[0] if paired else latent(rng, g, icc)[0]
        a, b = values(za, metric), values(zb, metric)
        if paired:
            old = (
                compare_stats.paired_success(a, b)
                if metric == "success"
                else compare_stats.paired_values(a, b, metric)
            )
            fn = paired_difference
        else:
            old = (
                compare_stats.unpaired_success(a, b)
                if metric == "success"
                else compare_stats.unpaired_values(a, b, metric)
            )
            fn = unpaired_difference
        oa, ob = observations(a, g, metric), observations(b, g, metric)
        design = PAIRED if paired else DESIGN
        t = fn(oa, ob, design, n_perm=N_PERM, seed=r)
        pct = fn(oa, ob, design, method="percentile", n_boot=N_BOOT, n_perm=N_PERM, seed=r)
        row_t, row_pct = (
            Family("null", (t,)).adjust().tests[0],
            Family("null", (pct,)).adjust().tests[0],
        )
        cover += [
            covers(old.low, old.high, 0),
            covers(t.low, t.high, 0),
            covers(pct.low, pct.high, 0),
        ]
        fp += [
            resolved(old.p, old.low, old.high),
            row_t.resolved,
            row_pct.resolved,
            t.p_permutation < 0.05,
        ]
    return {
        **dict(zip(("c_old", "c_t", "c_pct"), cover / reps, strict=True)),
        **dict(zip(("fp_old", "fp_t", "fp_pct", "fp_perm"), fp / reps, strict=True)),
    }


def gee_side_by_side(seed: int) -> list[str]:
    """The new intervals beside statsmodels' on one simulated binary data set (30 clusters)."""
    import statsmodels.api as sm

    rng = np.random.default_rng(seed)
    g = 30
    y = values(latent(rng, g, 0.3)[0], "success")
    obs = observations(y, g, "success")
    groups = obs.labels["agent_seed"]
    x = np.ones((y.size, 1))
    rows = [
        (
            f"new {m}" + (" (logit)" if m == "cluster_t" else ""),
            estimate_mean(obs, DESIGN, method=m, bounds=(0, 1), n_boot=N_BOOT, seed=seed),
        )
        for m in ("cluster_t", "percentile", "bca", "gee")
    ]
    lines = [f"  {'method':<44}{'estimate':>9}{'low':>9}{'high':>9}{'se':>9}"]
    for name, e in rows:
        lines.append(f"  {name:<44}{e.estimate:9.4f}{e.low:9.4f}{e.high:9.4f}{e.se:9.4f}")
    new_raw = estimate_mean(obs, DESIGN, n_boot=N_BOOT)
    lines.append(
        f"  {'new cluster_t (no bounds)':<44}{new_raw.estimate:9.4f}{new_raw.low:9.4f}"
        f"{new_raw.high:9.4f}{new_raw.se:9.4f}"
    )
    fits = [
        (
            "statsmodels GEE exchangeable, robust (z)",
            sm.GEE(y, x, groups=groups, cov_struct=sm.cov_struct.Exchangeable()).fit(),
        ),
        (
            "statsmodels GEE independence, robust (z)",
            sm.GEE(y, x, groups=groups, cov_struct=sm.cov_struct.Independence()).fit(),
        ),
        (
            "statsmodels OLS cov_type=cluster (t, G-1 df)",
            sm.OLS(y, x).fit(cov_type="cluster", cov_kwds={"groups": groups}, use_t=True),
        ),
    ]
    for name, fit in fits:
        low, high = fit.conf_int()[0]
        lines.append(f"  {name:<44}{fit.params[0]:9.4f}{low:9.4f}{high:9.4f}{fit.bse[0]:9.4f}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=300, help="data sets per scenario")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    mean_jobs = [
        (m, icc, g, args.reps, args.seed * 1000 + k)
        for k, (m, icc, g) in enumerate((m, i, g) for m in METRICS for i in ICCS for g in CLUSTERS)
    ]
    diff_jobs = [
        (m, p, icc, g, args.reps, args.seed * 1000 + 100 + k)
        for k, (m, p, icc, g) in enumerate(
            (m, p, i, g) for p in (True, False) for m in METRICS for i in ICCS for g in CLUSTERS
        )
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        means = list(pool.map(mean_case, mean_jobs))
        diffs = list(pool.map(diff_case, diff_jobs))
    print(
        f"Coverage of 95% intervals for the mean ({args.reps} data sets each; "
        f"{EPISODES} episodes x {ITEMS} items per cluster)"
    )
    print(
        f"  {'metric':<8}{'ICC':>5}{'G':>5}  {'OLD items':>10}{'NEW t':>8}{'NEW pct':>9}{'NEW BCa':>9}"
    )
    for (m, icc, g, *_), r in zip(mean_jobs, means, strict=True):
        print(
            f"  {m:<8}{icc:5.1f}{g:5d}  {r['old']:10.3f}{r['t']:8.3f}{r['pct']:9.3f}{r['bca']:9.3f}"
        )
    print()
    print("Differences under a true null: coverage of 0, and the rate of resolved verdicts at 5%")
    print(
        f"  {'design':<9}{'metric':<8}{'ICC':>5}{'G':>5}  {'cov OLD':>8}{'cov t':>7}{'cov pct':>8}  "
        f"{'FP OLD':>7}{'FP t':>7}{'FP pct':>7}{'FP perm':>8}"
    )
    for (m, paired, icc, g, *_), r in zip(diff_jobs, diffs, strict=True):
        design = "paired" if paired else "unpaired"
        print(
            f"  {design:<9}{m:<8}{icc:5.1f}{g:5d}  {r['c_old']:8.3f}{r['c_t']:7.3f}{r['c_pct']:8.3f}  "
            f"{r['fp_old']:7.3f}{r['fp_t']:7.3f}{r['fp_pct']:7.3f}{r['fp_perm']:8.3f}"
        )
    print()
    print(
        "One simulated success data set (30 clusters, ICC 0.3): new intervals beside statsmodels'"
    )
    print("\n".join(gee_side_by_side(args.seed)))
    print(f"\n{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
