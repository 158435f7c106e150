"""compare's statistics against published values, closed forms, scipy and simulation.

The older tests (McNemar, Newcombe, Fisher, paired t, Welch, `holm`, `judge`) are still used
by the studies; compare's own verdicts come from `analysis.stats` (test_compare_layer.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import analysis.compare_stats as cs
from analysis.compare_stats import (
    holm,
    judge,
    paired_success,
    paired_values,
    unpaired_success,
    wilson,
)
from pipelines.cli import main


def _outcomes(n11: int, n10: int, n01: int, n00: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1] * n11 + [1] * n10 + [0] * n01 + [0] * n00, bool)
    b = np.array([1] * n11 + [0] * n10 + [1] * n01 + [0] * n00, bool)
    return a, b


def test_unpaired_interval_is_newcombes_published_example() -> None:
    """Newcombe (1998), independent proportions, method 10: 56/70 - 48/80 -> 0.0524 to 0.3339."""
    a = np.array([1] * 48 + [0] * 32, bool)
    b = np.array([1] * 56 + [0] * 14, bool)
    r = unpaired_success(a, b)
    assert (round(r.diff, 4), round(r.low, 4), round(r.high, 4)) == (0.2, 0.0524, 0.3339)
    assert r.p == pytest.approx(stats.fisher_exact([[56, 14], [48, 32]]).pvalue)


def test_mcnemar_is_the_exact_binomial_on_discordant_pairs() -> None:
    a, b = _outcomes(36, 12, 2, 0)
    r = paired_success(a, b)
    assert r.diff == pytest.approx(-0.2) and r.extra == {"A only": 12, "B only": 2, "both": 36, "neither": 0}
    assert r.p == pytest.approx(2 * (1 + 14 + 91) / 2**14)  # 2 P(X <= 2), X ~ Bin(14, 1/2)
    assert -1 <= r.low < r.diff < r.high <= 1


def test_paired_interval_covers_at_its_nominal_rate() -> None:
    rng = np.random.default_rng(0)
    hits, trials = 0, 1500
    for _ in range(trials):  # correlated pairs with P(A) = 0.7 and P(B) = 0.55 exactly
        u = rng.random(40)
        v = np.where(rng.random(40) < 0.6, u, rng.random(40))  # uniform, and tied to u 60% of the time
        r = paired_success(u < 0.7, v < 0.55)
        hits += r.low <= 0.55 - 0.7 <= r.high
    assert 0.92 <= hits / trials <= 0.995


def test_paired_t_interval_is_the_textbook_formula() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(50, 10, 30)
    b = a + rng.normal(-3, 4, 30)
    r = paired_values(a, b, "reward")
    d = b - a
    half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d))
    assert (r.low, r.high) == pytest.approx((d.mean() - half, d.mean() + half))
    assert r.extra["wilcoxon p"] == pytest.approx(stats.wilcoxon(d).pvalue)


def test_holm_and_wilson() -> None:
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, math.nan]) == [0.5, math.nan] or math.isnan(holm([0.5, math.nan])[1])
    low, high = wilson(8, 10)
    assert (round(low, 4), round(high, 4)) == (0.4902, 0.9433)  # the Wilson interval of 8/10


def test_verdicts() -> None:
    a, b = _outcomes(10, 15, 0, 5)  # B lost 15 of A's 25 successes, gained none
    worse = paired_success(a, b)
    better = paired_success(b, a)
    few = paired_success(*_outcomes(2, 3, 0, 0))
    for r in (worse, better, few):
        r.better = 1
    judge([worse, better, few])
    assert (worse.verdict, better.verdict, few.verdict) == ("REGRESSED", "IMPROVED", "UNDERPOWERED")


def _metrics(path: Path, successes: list[bool], seeds: list[int]) -> Path:
    episodes = [{"status": "ok", "episode": {"task": "pour", "seed": s, "success": ok, "reward": 100.0 * ok}}
                for s, ok in zip(seeds, successes, strict=True)]  # fmt: skip
    doc = {"format": "rolldeck.metrics", "version": 1, "episodes": episodes, "runs": [{
        "path": str(path), "task": "pour", "policy": "x", "encoder": "",
        "policy_summary": {"success_rate": float(np.mean(successes)), "mean_reward": 100.0 * float(np.mean(successes)),
                           "episodes": len(successes), "reward_std": 1.0}}]}  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


def test_compare_pairs_by_seed_and_fails_on_a_regression(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seeds = list(range(30))
    a = _metrics(tmp_path / "a.json", [True] * 30, seeds)
    b = _metrics(tmp_path / "b.json", [i >= 12 for i in seeds], seeds)
    assert main(["compare", str(a), str(b), "--fail-on", "regressed"]) == 1
    out = capsys.readouterr().out
    assert "paired by scene seed: 30 pair(s)" in out and "REGRESSED" in out and "paired cluster t" in out
    assert "family: 2 tests, Holm" in out and "unit: episode; paired on scene seed; random levels: episode (top)" in out
    assert main(["compare", str(a), str(b)]) == 0
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "--json"]) == 0
    tests = json.loads(capsys.readouterr().out)["episode_tests"]
    success = next(t for t in tests["tests"] if t["figure"] == "success_rate")
    assert tests["matching"]["paired"] and success["extra"]["A only"] == 12 and success["verdict"] == "REGRESSED"
    twice = _metrics(tmp_path / "c.json", [True] * 30, [0] * 30)  # one seed thirty times: nothing to pair
    assert main(["compare", str(a), str(twice)]) == 0
    assert "UNPAIRED (a side holds a scene seed twice)" in capsys.readouterr().out


# ---------------------------------------------------------------- statsmodels on the same arrays


@pytest.mark.parametrize("seed", range(8))
def test_success_figures_agree_with_statsmodels(seed: int) -> None:
    from statsmodels.stats.contingency_tables import mcnemar
    from statsmodels.stats.proportion import confint_proportions_2indep, proportion_confint

    rng = np.random.default_rng(seed)
    n = int(rng.integers(12, 80))
    a = rng.random(n) < rng.uniform(0.2, 0.8)
    b = np.where(rng.random(n) < 0.7, a, rng.random(n) < rng.uniform(0.2, 0.8))
    k = int(a.sum())
    assert np.allclose(cs.wilson(k, n), proportion_confint(k, n, method="wilson"), atol=1e-12)
    paired = cs.paired_success(a, b)
    table = [[int(np.sum(a & b)), int(np.sum(a & ~b))], [int(np.sum(~a & b)), int(np.sum(~a & ~b))]]
    assert paired.p == pytest.approx(mcnemar(table, exact=True).pvalue, abs=1e-12)
    b2 = rng.random(n + 7) < rng.uniform(0.2, 0.8)  # another size: an independent sample
    unpaired = cs.unpaired_success(a, b2)
    low, high = confint_proportions_2indep(int(b2.sum()), len(b2), k, n, method="newcomb")
    assert (unpaired.low, unpaired.high) == (pytest.approx(low, abs=1e-12), pytest.approx(high, abs=1e-12))


@pytest.mark.parametrize("seed", range(8))
def test_value_figures_and_holm_agree_with_statsmodels(seed: int) -> None:
    from statsmodels.stats.multitest import multipletests
    from statsmodels.stats.weightstats import CompareMeans, DescrStatsW

    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(10, 60))
    a = rng.normal(50, 15, n)
    b = a + rng.normal(rng.uniform(-5, 5), 8, n)
    paired = cs.paired_values(a, b, "reward")
    stats_d = DescrStatsW(b - a)
    assert (paired.low, paired.high) == tuple(pytest.approx(v, rel=1e-10) for v in stats_d.tconfint_mean())
    assert paired.p == pytest.approx(stats_d.ttest_mean()[1], rel=1e-10)
    c = rng.normal(55, 25, n + 5)
    unpaired = cs.unpaired_values(a, c, "reward")
    compare = CompareMeans(DescrStatsW(c), DescrStatsW(a))
    assert (unpaired.low, unpaired.high) == tuple(
        pytest.approx(v, rel=1e-10) for v in compare.tconfint_diff(usevar="unequal")
    )
    assert unpaired.p == pytest.approx(compare.ttest_ind(usevar="unequal")[1], rel=1e-10)
    p = list(rng.uniform(0, 0.2, 6))
    assert np.allclose(cs.holm(p), multipletests(p, method="holm")[1], atol=1e-12)
