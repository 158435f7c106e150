"""`rolldeck compare`'s per-episode tests, made by the statistics layer (`analysis.stats`).

The unit is always the episode; the design depends on the sides:

* One run a side (one agent each): episodes are the top (only) random level. Where both
  sides hold each (task, scene seed) once and share some, the episodes they share pair by
  scene seed (`paired_difference`: the paired t on per-episode differences; conclusions are
  about those scenes and those two agents). Otherwise every episode is used unpaired
  (`unpaired_difference`, Welch's t) and the table says why: a side has no episodes, a side
  holds a (task, scene seed) twice, or the sides share none (another task, other seeds).
* Several runs on a side (seed runs, one run = one agent): the top level is the agent seed.
  Where every run of both sides records a distinct agent seed (`agent_seed` in its config),
  the sides share at least two, and each holds every (agent seed, task, scene seed) once,
  episodes pair by scene seed within agent seeds and the t runs on agent seeds. Otherwise
  each side's runs are clusters, compared unpaired at the agent level (Welch's t on the two
  sides' cluster-robust SEs), which ignores any shared scenes (conservative).

Every figure compared (success, reward and every other per-episode number) is one test, and
all of them form one Holm family (`analysis.compare_stats.judge_family`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Any

import numpy as np

from analysis.compare_stats import CORRECTION, Comparison, from_difference, judge_family
from analysis.metrics.stats import reward_bounds
from analysis.stats import Design, Observations, difference
from analysis.stats.identity import printable

BETTER: dict[str, int] = {
    "reward": 1,
    "success_rate": 1,
    "extra/spheres_in_target": 1,
    "extra/spheres_spilled": -1,
    "extra/final_distance": -1,
    "time_to_first_sphere_s": -1,
    "action_speed_rms": -1,
    "action_accel_rms": -1,
    "action_jerk_rms": -1,
    "segmentation/fg_ari": 1,
    "segmentation/object_fg_ari": 1,
    "segmentation/miou": 1,
}
"""Figures whose better direction is known (+1 higher, -1 lower); others are only CHANGED."""
NOT_OUTCOMES = frozenset({"seed", "episode_index", "n_objects", "n_spheres", "duration_s", "length"})
"""Per-episode numbers that describe the setting, not how the policy did."""
REWARD_FIGURES = ("reward", "extra/initial_reward")
"""Figures in the task's reward range (`analysis.metrics.stats.REWARD_RANGES`)."""


@dataclasses.dataclass(frozen=True)
class _Episode:
    run: str
    task: str
    seed: int
    numbers: dict[str, float]


def _numbers(e: dict[str, Any]) -> dict[str, float] | None:
    """One metrics-document episode's outcome numbers (None unless it was evaluated)."""
    if e.get("status") != "ok" or not isinstance(e.get("episode"), dict):
        return None
    ep = e["episode"]
    values = {k: float(v) for k, v in ep.items() if isinstance(v, int | float) and not isinstance(v, bool)
              and k not in NOT_OUTCOMES}  # fmt: skip
    values["success_rate"] = float(bool(ep.get("success")))
    for k, v in (e.get("segmentation") or {}).items():
        if isinstance(v, int | float) and not isinstance(v, bool) and not k.endswith("frames"):
            values[f"segmentation/{k}"] = float(v)
    return values


def _side(doc: dict[str, Any]) -> list[_Episode]:
    """Every evaluated episode of a side, in order (an episode without `run` is in run "")."""
    out = []
    for e in doc.get("episodes", []):
        values = _numbers(e)
        if values is not None:
            ep = e["episode"]
            out.append(_Episode(str(e.get("run") or ""), str(ep.get("task")), int(ep.get("seed", -1)), values))
    return out


def _keys(doc: dict[str, Any]) -> list[tuple[str, int]]:
    """(task, scene seed) of every evaluated episode of a side, in order (repeats kept)."""
    return [(e.task, e.seed) for e in _side(doc)]


def seed_ranges(seeds: list[int]) -> str:
    """Scene seeds as ranges: [0, 1, 2, 5] -> "0-2, 5" (the first 4 ranges, then "...")."""
    runs: list[list[int]] = []
    for s in sorted(set(seeds)):
        if runs and runs[-1][1] == s - 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    parts = [str(lo) if lo == hi else f"{lo}-{hi}" for lo, hi in runs]
    return ", ".join(parts[:4]) + (", ..." if len(parts) > 4 else "")


def unpaired_reason(a: dict[str, Any], b: dict[str, Any]) -> tuple[str, str]:
    """Why the episodes of A and B cannot be paired by (task, scene seed): (reason, detail)."""
    ka, kb = _keys(a), _keys(b)
    if not ka or not kb:
        return "a side has no episodes", ""
    for side, keys in (("A", ka), ("B", kb)):
        counts = Counter(keys)
        twice = sorted(k for k, n in counts.items() if n > 1)
        if twice:
            (task, seed), more = twice[0], f" (and {len(twice) - 1} more seeds)" if len(twice) > 1 else ""
            return "a side holds a scene seed twice", f"{side} has {printable(task)} seed {seed} {counts[twice[0]]} times{more}"
    ta, tb = {t for t, _ in ka}, {t for t, _ in kb}
    if not ta & tb:
        return "the sides share no task", f"A is {printable('+'.join(sorted(ta)))}, B is {printable('+'.join(sorted(tb)))}"
    sa = seed_ranges([s for t, s in ka if t in tb])
    sb = seed_ranges([s for t, s in kb if t in ta])
    return "the sides share no scene seed", f"A has seeds {sa}, B has seeds {sb}"


def _agent_seeds(doc: dict[str, Any], runs: set[str]) -> dict[str, int] | None:
    """Run path -> its agent seed, when every run of `runs` records a distinct one."""
    recorded = {str(r.get("path")): r.get("agent_seed") for r in doc.get("runs", [])}
    seeds: dict[str, int] = {}
    for run in runs:
        seed = recorded.get(run)
        if not isinstance(seed, int) or isinstance(seed, bool):
            return None
        seeds[run] = seed
    return seeds if len(set(seeds.values())) == len(seeds) else None


@dataclasses.dataclass
class _Plan:
    """How the two sides' episodes enter the layer: the design and each episode's labels."""

    levels: tuple[str, ...]
    paired: bool
    labels_a: list[dict[str, str]]
    labels_b: list[dict[str, str]]
    how: dict[str, Any]


def _scene(e: _Episode) -> str:
    return f"{e.seed}:{e.task}"


def _plan(a: dict[str, Any], b: dict[str, Any], ea: list[_Episode], eb: list[_Episode]) -> _Plan:
    """The design: episodes top with one run a side, agent seeds top with several."""
    runs_a, runs_b = {e.run for e in ea}, {e.run for e in eb}
    if len(runs_a) <= 1 and len(runs_b) <= 1:
        ka, kb = [_scene(e) for e in ea], [_scene(e) for e in eb]
        shared = set(ka) & set(kb)
        if ka and kb and len(set(ka)) == len(ka) and len(set(kb)) == len(kb) and shared:
            how = {"paired": True, "pairs": len(shared), "only_a": len(set(ka) - shared),
                   "only_b": len(set(kb) - shared)}  # fmt: skip
            return _Plan(("episode",), True, [{"episode": k, "scene_seed": k} for k in ka],
                         [{"episode": k, "scene_seed": k} for k in kb], how)  # fmt: skip
        why, detail = unpaired_reason(a, b)
        how = {"paired": False, "a": len(ea), "b": len(eb), "why": why, "detail": detail}
        return _Plan(("episode",), False, [{"episode": f"{i}"} for i in range(len(ea))],
                     [{"episode": f"{i}"} for i in range(len(eb))], how)  # fmt: skip
    seeds_a, seeds_b = _agent_seeds(a, runs_a), _agent_seeds(b, runs_b)
    why, detail = "", ""
    if min(len(runs_a), len(runs_b)) < 2:
        why, detail = "a side is a single run", f"A has {len(runs_a)} run(s), B has {len(runs_b)}"
    elif seeds_a is None or seeds_b is None:
        why = "the runs record no distinct agent seed to pair by"
    elif len(set(seeds_a.values()) & set(seeds_b.values())) < 2:
        why = "the sides share fewer than 2 agent seeds"
        detail = f"A has {sorted(seeds_a.values())}, B has {sorted(seeds_b.values())}"
    else:
        ka = [f"{seeds_a[e.run]}|{_scene(e)}" for e in ea]
        kb = [f"{seeds_b[e.run]}|{_scene(e)}" for e in eb]
        shared = set(ka) & set(kb)
        if len(set(ka)) != len(ka) or len(set(kb)) != len(kb):
            why = "a side holds a scene seed twice within an agent seed"
        elif not shared:
            why = "the sides share no scene seed within an agent seed"
        else:
            how = {"paired": True, "pairs": len(shared), "only_a": len(set(ka) - shared),
                   "only_b": len(set(kb) - shared)}  # fmt: skip
            lab_a = [{"agent_seed": str(seeds_a[e.run]), "episode": _scene(e), "scene_seed": _scene(e)} for e in ea]
            lab_b = [{"agent_seed": str(seeds_b[e.run]), "episode": _scene(e), "scene_seed": _scene(e)} for e in eb]
            return _Plan(("agent_seed", "episode"), True, lab_a, lab_b, how)
    how = {"paired": False, "a": len(ea), "b": len(eb), "why": why, "detail": detail}
    return _Plan(("agent_seed", "episode"), False,
                 [{"agent_seed": f"A:{e.run}", "episode": f"{i}"} for i, e in enumerate(ea)],
                 [{"agent_seed": f"B:{e.run}", "episode": f"{i}"} for i, e in enumerate(eb)], how)  # fmt: skip


def _design_text(plan: _Plan, ea: list[_Episode], eb: list[_Episode]) -> str:
    if plan.levels[0] == "episode":
        pairing = "paired on scene seed; " if plan.paired else ""
        return f"unit: episode; {pairing}random levels: episode (top)"
    if plan.paired:
        shared = {lab["agent_seed"] for lab in plan.labels_a} & {lab["agent_seed"] for lab in plan.labels_b}
        return (f"unit: episode; paired on scene seed within agent seed; random levels: agent seed "
                f"({len(shared)} shared, top), episode")  # fmt: skip
    runs = f"A {len({e.run for e in ea})} run(s), B {len({e.run for e in eb})} run(s)"
    return f"unit: episode; random levels: agent seed ({runs}, top), episode"


def _observations(
    side: list[_Episode], labels: list[dict[str, str]], name: str, levels: tuple[str, ...]
) -> Observations:
    """One side's `name` values with their design labels (episodes lacking it left out)."""
    keep = [i for i, e in enumerate(side) if name in e.numbers]
    values = np.array([side[i].numbers[name] for i in keep], np.float64)
    cols = {k: np.array([labels[i][k] for i in keep], dtype=str) for k in (*levels, "scene_seed")
            if all(k in labels[i] for i in keep)}  # fmt: skip
    return Observations(values, cols, metric=name)


def _success_counts(obs_a: Observations, obs_b: Observations) -> dict[str, int]:
    """Both / A only / B only / neither over the matched (top, scene) pairs of success."""

    def by_key(obs: Observations) -> dict[tuple[str, ...], float]:
        keys = zip(*(obs.labels[k] for k in sorted(obs.labels)), strict=True)
        return {k: v for k, v in zip(keys, obs.values, strict=True) if math.isfinite(v)}

    ka, kb = by_key(obs_a), by_key(obs_b)
    pairs = [(bool(ka[k] > 0), bool(kb[k] > 0)) for k in ka.keys() & kb.keys()]
    return {"A only": sum(x and not y for x, y in pairs), "B only": sum(y and not x for x, y in pairs),
            "both": sum(x and y for x, y in pairs), "neither": sum(not (x or y) for x, y in pairs)}  # fmt: skip


def episode_tests(a: dict[str, Any], b: dict[str, Any]) -> tuple[list[Comparison], dict[str, Any]]:
    """Every per-episode figure of A against B, judged as one family; plus how they were matched.

    Returns:
        (rows in figure order, `how`): `how` holds `paired` and its counts (`pairs`,
        `only_a`, `only_b`; or `a`, `b`, `why`, `detail`), `design` (levels, unit, paired_on,
        text) and `family` (size, correction, alpha, the intervals' confidence, resolved).
    """
    ea, eb = _side(a), _side(b)
    plan = _plan(a, b, ea, eb)
    design = Design(levels=plan.levels, unit="episode", paired_on="scene_seed" if plan.paired else None)
    if plan.paired:  # the figures every matched episode of both sides holds
        def key(lab: dict[str, str]) -> tuple[str, str]:
            return lab.get("agent_seed", ""), lab["scene_seed"]

        shared = {key(x) for x in plan.labels_a} & {key(x) for x in plan.labels_b}
        used = [e for side, labels in ((ea, plan.labels_a), (eb, plan.labels_b))
                for e, lab in zip(side, labels, strict=True) if key(lab) in shared]  # fmt: skip
    else:
        used = ea + eb if ea and eb else []
    names = sorted(set.intersection(*(set(e.numbers) for e in used))) if used else []
    span_reward = reward_bounds({e.task for e in ea + eb})
    spans = {"success_rate": 1.0}
    if span_reward is not None:
        spans.update({f: span_reward[1] - span_reward[0] for f in REWARD_FIGURES})
    rows, tests = [], []
    for name in names:
        obs_a = _observations(ea, plan.labels_a, name, plan.levels)
        obs_b = _observations(eb, plan.labels_b, name, plan.levels)
        test = difference(obs_b, obs_a, design, compare="B - A")
        if plan.paired:
            n = test.n_units
        else:
            n = int(min(np.isfinite(obs_a.values).sum(), np.isfinite(obs_b.values).sum()))
        if n == 0:
            continue
        row = from_difference(test, n=n, better=BETTER.get(name, 0))
        if plan.paired and name == "success_rate":
            row.extra.update(_success_counts(obs_a, obs_b))
        rows.append(row)
        tests.append(test)
    result = judge_family(rows, tests, spans=spans)
    plan.how["design"] = {"unit": "episode", "levels": list(plan.levels), "top": plan.levels[0],
                          "paired_on": design.paired_on, "text": _design_text(plan, ea, eb)}  # fmt: skip
    confidence = rows[0].confidence if rows else math.nan
    plan.how["family"] = {"size": result.size, "correction": CORRECTION, "alpha": result.alpha,
                          "confidence": confidence, "resolved": [r.figure for r in rows if r.resolved]}  # fmt: skip
    return rows, plan.how


def verdict_table(rows: list[Comparison], how: dict[str, Any]) -> list[str]:
    """The tests as text lines: how episodes were matched, the design, the family, the rows."""
    if how["paired"]:
        within = " within agent seed" if how.get("design", {}).get("top") == "agent_seed" else ""
        head = (f"per episode, paired by scene seed{within}: {how['pairs']} pair(s)"
                + (f" ({how['only_a']} only in A, {how['only_b']} only in B, not used)" if how["only_a"] or how["only_b"]
                   else ""))  # fmt: skip
    else:
        head = f"per episode, UNPAIRED ({how['why']}): {how.get('a', 0)} vs {how.get('b', 0)} episode(s)"
        head += f"; {how['detail']}" if how.get("detail") else ""
    lines = [head]
    if "design" in how:
        lines.append(f"  {how['design']['text']}")
    if not rows:
        return [*lines, "  (no per-episode figure on both sides)"]
    family = how.get("family") or {}
    conf = rows[0].confidence
    lines.append(
        f"  family: {family.get('size', len(rows))} tests, Holm (alpha {family.get('alpha', 0.05):g}); "
        f"intervals simultaneous at {100 * conf:.4g}%; resolved: adjusted p < {family.get('alpha', 0.05):g} "
        "and the interval excludes 0"
    )
    width = max(len(printable(r.figure)) for r in rows)
    label = f"{100 * conf:.4g}% interval"
    lines.append(f"  {'figure':<{width}}  {'A':>9}  {'B':>9}  {'B - A':>9}  {label:>21}  "
                 f"{'p (Holm)':>9}  {'MDD':>8}  verdict      test")  # fmt: skip
    for r in rows:
        interval = f"[{_g(r.low)}, {_g(r.high)}]"
        test = r.test + (f" ({r.note})" if r.note else "")
        lines.append(f"  {printable(r.figure):<{width}}  {_g(r.a):>9}  {_g(r.b):>9}  {_g(r.diff):>9}  {interval:>21}  "
                     f"{_g(r.p_holm):>9}  {_g(r.mdd):>8}  {r.verdict:<12} {test}")  # fmt: skip
    return lines


def _g(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4g}"
