"""analysis.studies.paired: rows as observations of the declared design, their paired
comparisons clustered at the seed, and "resolved" only from the table's family."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.stats import Family, adjust_p
from analysis.studies.paired import (
    DESIGN,
    compare_rows,
    estimate,
    family_doc,
    family_rows,
    observations,
    pooled_compare,
    resolved,
)


def _row(rng: np.random.Generator, seeds: int, scenes: int, p: float, reward: float = 20.0,
         first_scene: int = 100) -> dict[int, list[dict]]:
    """{seed: episodes}, scene seeds first_scene.. for every seed (the same scenes)."""
    out = {}
    for k in range(seeds):
        shift = rng.normal(0, 0.05)
        out[k] = [{"seed": first_scene + i, "success": bool(rng.random() < p + shift),
                   "reward": float(np.clip(reward + rng.normal(0, 5), 0, 100))} for i in range(scenes)]
    return out


def test_the_design_is_rollouts_within_seeds_paired_on_the_scene() -> None:
    assert DESIGN.levels == ("agent_seed", "scene_seed") and DESIGN.top == "agent_seed"
    assert DESIGN.unit == "scene_seed" and DESIGN.paired_on == "scene_seed"
    row = {0: [{"seed": 7, "success": True}, {"seed": 8, "success": False}]}
    obs = observations(row, "success", seeds=[0, 1, 2])  # one seed: repeated under each seed index
    assert obs.labels["agent_seed"].tolist() == [0, 0, 1, 1, 2, 2]
    assert obs.labels["scene_seed"].tolist() == [7, 8] * 3 and obs.values.tolist() == [1, 0] * 3
    pooled = observations(row, "success", stratum="2obj")
    assert pooled.labels["scene_seed"].tolist() == ["2obj:7", "2obj:8"]


def test_a_paired_difference_is_the_paired_t_test_of_seed_means() -> None:
    rng = np.random.default_rng(0)
    a, b = _row(rng, 5, 40, 0.4), _row(rng, 5, 40, 0.6)
    d = compare_rows(b, a, metric="success", compare="b - a")
    per_seed = [np.mean([e["success"] for e in b[k]]) - np.mean([e["success"] for e in a[k]]) for k in range(5)]
    assert d.estimate == pytest.approx(np.mean(per_seed))
    assert d.se == pytest.approx(np.std(per_seed, ddof=1) / np.sqrt(5))
    assert d.p_t == pytest.approx(stats.ttest_1samp(per_seed, 0).pvalue)
    assert d.p == d.p_t  # 40 scenes per agent: agent means are normal, the t test stands alone
    assert (d.n_clusters, d.n_units, d.df, d.paired) == (5, 200, 4.0, True)
    assert d.name == "b - a: success"


def test_a_single_seed_row_pairs_with_every_seed_of_the_other() -> None:
    rng = np.random.default_rng(1)
    expert, agents = _row(rng, 1, 10, 0.9), _row(rng, 3, 10, 0.3)
    d = compare_rows(expert, agents, metric="success", compare="expert - agents")
    assert (d.n_clusters, d.n_units, d.unmatched) == (3, 30, 0)
    expert_rate = np.mean([e["success"] for e in expert[0]])
    assert d.mean_first == pytest.approx(expert_rate)


def test_row_intervals_cluster_at_the_seed_and_stay_in_range() -> None:
    rng = np.random.default_rng(2)
    row = _row(rng, 2, 50, 0.05)
    est = estimate(row, "success", bounds=(0.0, 1.0))
    assert (est.n_clusters, est.n_units, est.level, est.df) == (2, 100, "agent_seed", 1.0)
    assert 0.0 <= est.low <= est.estimate <= est.high <= 1.0  # 1 df: wide, yet inside [0, 1]
    rates = [np.mean([e["success"] for e in row[k]]) for k in row]
    assert est.estimate == pytest.approx(np.mean(rates))
    one = estimate({0: row[0]}, "reward", bounds=(0.0, 100.0))
    assert np.isnan(one.low) and one.note == "fewer than 2 clusters"  # one agent: no interval


def test_five_agents_of_many_scenes_resolve_but_three_scenes_each_need_the_sign_flip() -> None:
    """Study A's 5 agents x 100 scenes: each agent's mean averages 100 rollouts, so the cluster
    t test stands alone and a clear difference is resolved. With 3 scenes per agent the agent
    means are far from normal and the exact sign flip (floor 2/32 = 0.0625) must agree."""
    rng = np.random.default_rng(6)
    d = compare_rows(_row(rng, 5, 100, 0.9), _row(rng, 5, 100, 0.1), metric="success", compare="a - b")
    assert d.p_t < 1e-3 and d.p == d.p_t
    assert resolved(family_rows(Family("one", (d,)), [{}])[0])
    few = compare_rows(_row(rng, 5, 3, 0.9), _row(rng, 5, 3, 0.1), metric="success", compare="a - b")
    assert few.p == max(few.p_t, few.p_permutation) and few.p >= 2 / 32
    assert not resolved(family_rows(Family("one", (few,)), [{}])[0])


def test_resolved_comes_only_from_the_whole_tables_family() -> None:
    rng = np.random.default_rng(3)
    ref = _row(rng, 10, 60, 0.3, reward=20.0)  # 10 agents: the sign flip's floor 2/2^10 clears Holm over 6
    rows = {"better": _row(rng, 10, 60, 0.8, reward=60.0), "same": ref, "bit": _row(rng, 10, 60, 0.36, reward=22.0)}
    tests, meta = [], []
    for name, row in rows.items():
        for metric in ("success", "reward"):
            tests.append(compare_rows(row, ref, metric=metric, compare=f"{name} - ref"))
            meta.append({"a": "ref", "b": name, "figure": metric})
    family = Family("table vs ref (success + reward)", tuple(tests), "holm")
    out = family_rows(family, meta)
    assert [r["p_adjusted"] for r in out] == pytest.approx(list(adjust_p([t.p for t in tests], "holm")))
    by = {(r["b"], r["figure"]): r for r in out}
    assert resolved(by["better", "success"]) and resolved(by["better", "reward"])
    assert not resolved(by["same", "success"]) and by["same", "success"]["estimate"] == 0
    assert all(r["family"] == family.name and r["confidence_adjusted"] == pytest.approx(1 - 0.05 / 6) for r in out)
    for r in out:  # resolved: the adjusted p < alpha and the adjusted interval clear of 0, nothing else
        clear = r["low_adjusted"] is not None and (r["low_adjusted"] > 0 or r["high_adjusted"] < 0)
        assert resolved(r) == (r["p_adjusted"] is not None and r["p_adjusted"] < 0.05 and clear)
    assert family_doc(family) == {"name": family.name, "size": 6, "correction": "holm", "alpha": 0.05,
                                  "confidence_adjusted": pytest.approx(1 - 0.05 / 6)}


def test_a_raw_p_below_alpha_is_not_resolved_when_the_family_says_no() -> None:
    rng = np.random.default_rng(0)
    ref = _row(rng, 10, 30, 0.5)
    tests = [compare_rows(_row(rng, 10, 30, 0.5 + 0.02 * i), ref, metric="success", compare=f"r{i} - ref")
             for i in range(8)]
    rows = family_rows(Family("eight rows vs ref", tuple(tests), "holm"), [{} for _ in tests])
    held = [r for t, r in zip(tests, rows, strict=True) if t.p < 0.05 and r["p_adjusted"] >= 0.05]
    assert held and not any(resolved(r) for r in held)  # significant alone, not after Holm over 8


def test_pooled_strata_keep_their_scenes_apart() -> None:
    rng = np.random.default_rng(5)
    strata = [(f"{n}obj", _row(rng, 3, 8, 0.7), _row(rng, 3, 8, 0.2)) for n in (1, 2)]
    d = pooled_compare(strata, metric="success", compare="a - b")
    assert (d.n_clusters, d.n_units) == (3, 48)  # scene seeds 100.. in both strata, not merged
    per_seed = [np.mean([e["success"] for _, a, _ in strata for e in a[k]])
                - np.mean([e["success"] for _, _, b in strata for e in b[k]]) for k in range(3)]
    assert d.estimate == pytest.approx(np.mean(per_seed))
