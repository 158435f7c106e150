"""compare's verdicts come from the statistics layer: one Holm family, paired by scene seed,
clustered at the agent seed for seed runs, bounded figures kept bounded."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from analysis.compare_paired import episode_tests, verdict_table
from analysis.stats import Design, Family, Observations, paired_difference
from pipelines.cli import main

Episode = tuple[int, bool, float, float]
"""(scene seed, success, reward, action_jerk_rms)."""


def _doc(runs: dict[str, list[Episode]], *, agent_seeds: dict[str, int] | None = None) -> dict[str, Any]:
    """A metrics document of push runs (run path -> its episodes)."""
    episodes = [{"status": "ok", "run": run, "episode": {"task": "push", "seed": s, "success": ok, "reward": r,
                                                         "action_jerk_rms": j}}
                for run, eps in runs.items() for s, ok, r, j in eps]  # fmt: skip
    summaries = [{"path": run, "task": "push", "policy": "x", "encoder": "",
                  "agent_seed": (agent_seeds or {}).get(run),
                  "policy_summary": {"success_rate": float(np.mean([e[1] for e in eps])),
                                     "mean_reward": float(np.mean([e[2] for e in eps])),
                                     "episodes": len(eps), "reward_std": 1.0}}
                 for run, eps in runs.items()]  # fmt: skip
    return {"format": "rolldeck.metrics", "version": 1, "runs": summaries, "episodes": episodes}


def _episodes(rng: np.random.Generator, n: int, *, rate: float, reward: float, first: int = 0) -> list[Episode]:
    return [(first + i, bool(rng.random() < rate), float(np.clip(rng.normal(reward, 10), 0, 100)),
             float(rng.normal(7, 1))) for i in range(n)]  # fmt: skip


def test_verdicts_are_the_familys_adjustment_of_paired_differences() -> None:
    rng = np.random.default_rng(3)
    ea = _episodes(rng, 24, rate=0.8, reward=70)
    eb = [(s, ok if rng.random() < 0.8 else not ok, float(np.clip(r - 6 + rng.normal(0, 3), 0, 100)), j + rng.normal(0.5, 0.2))
          for s, ok, r, j in ea]  # fmt: skip
    rows, how = episode_tests(_doc({"a": ea}), _doc({"b": eb}))
    assert how["paired"] and how["pairs"] == 24 and how["design"]["top"] == "episode"
    assert how["family"]["size"] == 3 and how["family"]["correction"] == "holm"
    design = Design(levels=("episode",), unit="episode", paired_on="scene_seed")
    tests = []
    for name, col in (("action_jerk_rms", 3), ("reward", 2), ("success_rate", 1)):
        def obs(eps: list[Episode], name: str = name, col: int = col) -> Observations:
            keys = np.array([f"{e[0]}:push" for e in eps])
            return Observations(np.array([float(e[col]) for e in eps]), {"episode": keys, "scene_seed": keys}, name)

        tests.append(paired_difference(obs(eb), obs(ea), design, compare="B - A"))
        d = np.array([float(b[col]) - float(a[col]) for a, b in zip(ea, eb, strict=True)])
        assert tests[-1].p == pytest.approx(stats.ttest_1samp(d, 0).pvalue)  # one pair per cluster: paired t
    adjusted = Family("compare B - A", tuple(tests)).adjust()
    assert [r.figure for r in rows] == ["action_jerk_rms", "reward", "success_rate"]
    for row, adj in zip(rows, adjusted.tests, strict=True):
        assert row.p == adj.test.p and row.p_holm == adj.p_adjusted and row.resolved == adj.resolved
        assert (row.low, row.high) == pytest.approx((max(adj.low, -100), min(adj.high, 100)))
        assert row.confidence == pytest.approx(1 - 0.05 / 3)
    verdicts = {r.figure: r.verdict for r in rows}
    assert verdicts["reward"] == "REGRESSED" and verdicts["action_jerk_rms"] == "REGRESSED"
    lines = verdict_table(rows, how)
    assert lines[1] == "  unit: episode; paired on scene seed; random levels: episode (top)"
    assert lines[2].startswith("  family: 3 tests, Holm (alpha 0.05); intervals simultaneous at 98.33%")


def _suspect_pair(tmp_path: Path) -> tuple[Path, Path]:
    """Reward raw p = 0.03 worse, success and jerk unchanged: Holm over 3 makes it 0.09 (SUSPECT)."""
    n = 20
    noise = np.random.default_rng(0).normal(0, 5, n)
    noise = (noise - noise.mean()) / noise.std(ddof=1) * 5
    shift = stats.t.ppf(1 - 0.015, n - 1) * 5 / np.sqrt(n)
    ea = [(i, True, 50.0, 7.0) for i in range(n)]
    eb = [(i, True, 50.0 - shift + noise[i], 7.0) for i in range(n)]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_doc({"a": ea})))
    b.write_text(json.dumps(_doc({"b": eb})))
    return a, b


def test_holm_over_success_and_reward_and_fail_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _suspect_pair(tmp_path)
    assert main(["compare", str(a), str(b), "--fail-on", "regressed"]) == 0
    out = capsys.readouterr().out
    assert "family: 3 tests, Holm" in out
    assert main(["compare", str(a), str(b), "--fail-on", "suspect", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)["episode_tests"]
    rows = {t["figure"]: t for t in doc["tests"]}
    assert rows["reward"]["p"] == pytest.approx(0.03) and rows["reward"]["verdict"] == "SUSPECT"
    assert rows["reward"]["p_holm"] == pytest.approx(0.09) and not rows["reward"]["resolved"]
    family = doc["matching"]["family"]
    assert family["size"] == 3 and family["resolved"] == [] and doc["matching"]["design"]["levels"] == ["episode"]


def test_bounded_figures_keep_their_difference_intervals_bounded() -> None:
    a = [(i, True, 100.0, 7.0) for i in range(12)]
    b = [(i, i == 0 or i == 1, 100.0 if i < 2 else 0.0, 7.0 + 0.1 * i) for i in range(12)]
    rows, how = episode_tests(_doc({"a": a}), _doc({"b": b}))
    by = {r.figure: r for r in rows}
    success, reward = by["success_rate"], by["reward"]
    assert success.diff == pytest.approx(-10 / 12) and reward.diff == pytest.approx(-1000 / 12)
    half = stats.t.ppf(1 - 0.05 / 6, 11) * np.std([1.0] * 2 + [0.0] * 10, ddof=1) / np.sqrt(12)
    assert success.diff - half < -1  # the t interval would leave [-1, 1] ...
    assert -1 <= success.low < success.high <= 1 and success.low == -1  # ... the shown one does not
    assert -100 <= reward.low < reward.high <= 100
    assert success.verdict == reward.verdict == "REGRESSED"


def _seed_runs(rng: np.random.Generator, prefix: str, shift: float) -> dict[str, list[Episode]]:
    out = {}
    for k in range(4):
        agent = rng.normal(0, 4)
        out[f"{prefix}/seed{k}"] = [(s, bool(rng.random() < 0.7), float(np.clip(60 + shift + agent + rng.normal(0, 8), 0, 100)),
                                     7.0 + rng.normal()) for s in range(10)]  # fmt: skip
    return out


def test_seed_groups_pair_scenes_within_agent_seeds() -> None:
    rng = np.random.default_rng(5)
    ra, rb = _seed_runs(rng, "A", 0.0), _seed_runs(rng, "B", -3.0)
    a = _doc(ra, agent_seeds={f"A/seed{k}": k for k in range(4)})
    b = _doc(rb, agent_seeds={f"B/seed{k}": k for k in range(4)})
    rows, how = episode_tests(a, b)
    assert how["paired"] and how["pairs"] == 40 and how["design"]["top"] == "agent_seed"
    assert how["design"]["text"] == (
        "unit: episode; paired on scene seed within agent seed; random levels: agent seed (4 shared, top), episode")
    reward = next(r for r in rows if r.figure == "reward")
    per_agent = [np.mean([e[2] for e in rb[f"B/seed{k}"]]) - np.mean([e[2] for e in ra[f"A/seed{k}"]]) for k in range(4)]
    assert reward.n_clusters == 4 and reward.level == "agent_seed" and reward.n == 40
    assert reward.p == pytest.approx(stats.ttest_1samp(per_agent, 0).pvalue)  # t on agent seeds, 3 df
    assert verdict_table(rows, how)[0] == "per episode, paired by scene seed within agent seed: 40 pair(s)"


def test_seed_groups_without_agent_seeds_are_clustered_unpaired_at_the_agent() -> None:
    rng = np.random.default_rng(6)
    ra, rb = _seed_runs(rng, "A", 0.0), _seed_runs(rng, "B", -3.0)
    rows, how = episode_tests(_doc(ra), _doc(rb))
    assert not how["paired"] and how["why"] == "the runs record no distinct agent seed to pair by"
    assert how["design"]["text"] == "unit: episode; random levels: agent seed (A 4 run(s), B 4 run(s), top), episode"
    reward = next(r for r in rows if r.figure == "reward")
    means = [[np.mean([e[2] for e in eps]) for eps in side.values()] for side in (ra, rb)]
    assert reward.p == pytest.approx(stats.ttest_ind(means[1], means[0], equal_var=False).pvalue)
    assert reward.n_clusters == 8 and reward.level == "agent_seed"


def test_one_run_against_seed_runs_has_no_agent_level_test() -> None:
    rng = np.random.default_rng(7)
    rows, how = episode_tests(_doc({"one": _episodes(rng, 40, rate=0.7, reward=60)}), _doc(_seed_runs(rng, "B", 0)))
    assert how["why"] == "a side is a single run" and how["detail"] == "A has 1 run(s), B has 4"
    assert rows and {r.verdict for r in rows} == {"UNDERPOWERED"}
    assert all(r.note == "fewer than 2 clusters in an arm" for r in rows)
