"""metrics.json's intervals: per run, episodes top (Wilson, t); per seed group, clustered at the
agent seed by `analysis.stats`; rates inside [0, 1] and percentage rewards inside [0, 100]."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

import analysis.compare_stats as cs
from analysis.aggregate import run_groups
from analysis.metrics.stats import (
    REWARD_RANGES,
    policy_summary,
    reward_bounds,
    seed_table,
    t_interval,
    wilson_interval,
)
from analysis.stats import Design, Observations, estimate_mean


def _expit(x: float) -> float:
    return 1 / (1 + math.exp(-x))


def test_one_wilson_nan_without_trials() -> None:
    assert cs.wilson is wilson_interval
    assert all(math.isnan(x) for x in cs.wilson(0, 0))


def test_a_seed_groups_success_interval_clusters_at_the_agent_not_the_pooled_episodes() -> None:
    runs = [([True] * 50 + [False] * 50, [50.0] * 100), ([True] * 95 + [False] * 5, [90.0] * 100)]
    t = seed_table([policy_summary(s, r) for s, r in runs], outcomes=runs)
    # closed form: two equal clusters, rates 0.5 and 0.95; SE of the mean of cluster means; logit t on 1 df
    est, se = 0.725, np.std([0.5, 0.95], ddof=1) / math.sqrt(2)
    half = stats.t.ppf(0.975, 1) * se / (est * (1 - est))
    eta = math.log(est / (1 - est))
    assert t["success_estimate"] == pytest.approx(est)
    assert t["success_interval"] == pytest.approx([_expit(eta - half), _expit(eta + half)])
    pooled = wilson_interval(145, 200)  # the old interval: 200 rollouts as if agents did not differ
    assert t["success_interval"][0] < pooled[0] and t["success_interval"][1] > pooled[1]
    assert t["design"] == "unit: episode; random levels: agent seed (2 runs, top), episode"
    assert "success_ci95" not in t and "reward_ci95" not in t  # the pooled Wilson is gone
    assert t["intervals"]["success"]["level"] == "agent_seed" and t["intervals"]["success"]["n_clusters"] == 2
    assert t["intervals"]["success"]["unit"] == "episode" and t["intervals"]["success"]["n_units"] == 200


def test_the_seed_table_is_estimate_mean_with_agent_seed_on_top() -> None:
    rng = np.random.default_rng(2)
    runs = [(list(rng.random(n) < p), list(np.clip(rng.normal(70, 20, n), 0, 100)))
            for n, p in ((30, 0.6), (25, 0.8), (40, 0.7), (30, 0.9))]  # fmt: skip
    t = seed_table([policy_summary(s, r) for s, r in runs], outcomes=runs, reward_range=(0.0, 100.0))
    agent = np.concatenate([[k] * len(s) for k, (s, _) in enumerate(runs)])
    episode = np.concatenate([np.arange(len(s)) for s, _ in runs])
    design = Design(levels=("agent_seed", "episode"), unit="episode")
    for name, col, bounds in (("success", 0, (0.0, 1.0)), ("reward", 1, (0.0, 100.0))):
        values = np.concatenate([np.asarray(r[col], float) for r in runs])
        want = estimate_mean(Observations(values, {"agent_seed": agent, "episode": episode}), design, bounds=bounds)
        assert t[f"{name}_interval"] == pytest.approx([want.low, want.high])
        assert t[f"{name}_estimate"] == pytest.approx(want.estimate)


def test_summaries_alone_rebuild_success_exactly_and_take_run_means_for_reward() -> None:
    runs = [([True, False, True], [10.0, 20.0, 30.0]), ([True, True, False, False], [5.0, 5.0, 40.0, 50.0])]
    summaries = [policy_summary(s, r) for s, r in runs]
    with_episodes, from_summaries = seed_table(summaries, outcomes=runs), seed_table(summaries)
    assert from_summaries["success_interval"] == pytest.approx(with_episodes["success_interval"])
    means = [20.0, 25.0]
    half = stats.t.ppf(0.975, 1) * np.std(means, ddof=1) / math.sqrt(2)
    assert from_summaries["reward_interval"] == pytest.approx([22.5 - half, 22.5 + half])
    assert from_summaries["design"].endswith("; reward: unit agent seed (run means)")


def test_one_run_has_no_agent_level_interval() -> None:
    t = seed_table([policy_summary([True, False], [10.0, 20.0])], outcomes=[([True, False], [10.0, 20.0])])
    assert all(math.isnan(x) for x in (*t["success_interval"], *t["reward_interval"]))
    assert t["intervals"]["success"]["note"] == "fewer than 2 clusters"
    assert t["design"] == "unit: episode; random levels: agent seed (1 run, top), episode"


def test_a_runs_reward_interval_is_t_on_episodes_and_stays_in_the_documented_range() -> None:
    rewards = [29.0, 99.0, 98.3, 92.8, 99.9, 41.0]  # its t interval reaches past 100
    unbounded = policy_summary([True] * 6, rewards)
    assert unbounded["reward_ci95"] == pytest.approx(list(t_interval(rewards)))
    assert unbounded["reward_ci95"][1] > 100 and unbounded["design"] == "unit: episode; random levels: episode (top)"
    bounded = policy_summary([True] * 6, rewards, reward_range=reward_bounds(["push"]))
    assert 0 <= bounded["reward_ci95"][0] < np.mean(rewards) < bounded["reward_ci95"][1] <= 100
    assert bounded["reward_bounds"] == [0.0, 100.0]
    outside = policy_summary([True] * 3, [10.0, 120.0, 50.0], reward_range=(0.0, 100.0))
    assert outside["reward_bounds"] is None and "outside the documented range [0, 100]" in outside["reward_note"]


def test_reward_ranges_only_where_documented() -> None:
    assert reward_bounds(["push", "pour"]) == (0.0, 100.0) and reward_bounds(["push"]) == REWARD_RANGES["push"]
    assert reward_bounds(["push", "somewhere-else"]) is None and reward_bounds([]) is None
    assert reward_bounds([None]) is None


_run = st.tuples(st.integers(1, 30), st.floats(0, 1), st.floats(0, 100), st.floats(0, 60))


@settings(max_examples=150, deadline=None)
@given(runs=st.lists(_run, min_size=1, max_size=6), seed=st.integers(0, 2**16))
def test_intervals_of_rates_and_percentage_rewards_stay_bounded(runs: list[tuple[int, float, float, float]],
                                                                 seed: int) -> None:
    rng = np.random.default_rng(seed)
    outcomes = [(list(rng.random(n) < p), list(np.clip(rng.normal(mu, sd, n), 0, 100))) for n, p, mu, sd in runs]
    summaries = [policy_summary(s, r, reward_range=(0.0, 100.0)) for s, r in outcomes]
    table = seed_table(summaries, outcomes=outcomes, reward_range=(0.0, 100.0))
    pairs = [(s["success_ci95"], 1.0) for s in summaries] + [(s["reward_ci95"], 100.0) for s in summaries]
    pairs += [(table["success_interval"], 1.0), (table["reward_interval"], 100.0)]
    for (low, high), top in pairs:
        assert (math.isnan(low) and math.isnan(high)) or 0.0 <= low <= high <= top


def test_groups_in_metrics_json_cluster_their_runs_episodes() -> None:
    def run(path: str, succ: list[bool], rew: list[float]) -> dict:
        return {"path": path, "task": "push", "policy": "expert", "encoder": None, "identity": {"task": "push"},
                "policy_summary": policy_summary(succ, rew, reward_range=(0.0, 100.0))}  # fmt: skip

    outcomes = {"r1": ([True] * 6, [80.0, 70.0, 75.0, 85.0, 99.0, 83.0]),
                "r2": ([True] * 4 + [False, True], [80.0, 82.0, 29.0, 93.0, 98.0, 81.0])}  # fmt: skip
    (group,) = run_groups([run(p, *o) for p, o in outcomes.items()], outcomes)
    assert group["seeds"] == 2 and group["design"] == "unit: episode; random levels: agent seed (2 runs, top), episode"
    assert group["intervals"]["reward"]["bounds"] == [0.0, 100.0]
    assert group["intervals"]["reward"]["n_units"] == 12 and group["intervals"]["reward"]["level"] == "agent_seed"
    assert 0 <= group["reward_interval"][0] <= group["reward_interval"][1] <= 100
