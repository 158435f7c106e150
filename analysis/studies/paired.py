"""Rows of a study table as observations of the statistics layer, and their comparisons.

A row is {seed index: [episode, ...]}, each episode a dict with its scene `seed` and one
value per metric (bc-pour: `success`, `reward`; latent-control: `success`,
`final_distance`). Every study of rows run on the same scene seeds shares one design
(`DESIGN`): the unit of analysis is the rollout (one scene of one seed); the random levels
are the row's seed (an agent's training seed, or a planner's sampling seed: the top level,
at which intervals and tests cluster) and the scene within it.

Pairing: seed index k of one row is matched with seed index k of the other, and within it
episodes pair by scene seed (`DESIGN.paired_on`), so both rows' rollouts of one scene move
together and the pairing stays inside the clustering (`analysis.stats.paired_difference`).
A row with a single seed (latent-control's deterministic expert) is paired with every seed
of the other row: its episodes are repeated under each of that row's seed indices. Its one
run is then shared by every cluster, so whatever spread its own seed would have is not in
the interval (the comparison is conditional on that run, as on the scenes).

Each table's comparisons form one `analysis.stats.Family`; `family_rows` writes each test
with the family's adjusted p, adjusted interval and its "resolved" flag (`Family.adjust`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from analysis.stats import (
    Design,
    Difference,
    Estimate,
    Family,
    Observations,
    estimate_mean,
    paired_difference,
)

Row = Mapping[int, Sequence[Mapping[str, Any]]]
"""Seed index -> that seed's episodes (dicts with the scene `seed` and the metrics)."""

DESIGN = Design(levels=("agent_seed", "scene_seed"), unit="scene_seed", paired_on="scene_seed")
"""Rollouts (scenes) within seeds; clustered at the seed; paired on the scene within it."""
METHOD = "cluster_t"
"""Intervals and tests: the cluster-robust t on seeds - 1 df (the sign-flip p beside it)."""
TEST = "paired cluster t (pairs: seed index, scene seed)"
"""How a comparison row is tested, in words."""


def observations(
    row: Row, metric: str, *, seeds: Iterable[int] | None = None, stratum: str | None = None
) -> Observations:
    """One row's values of `metric` as a tidy table labelled by seed and scene.

    Args:
        row: Seed index -> episodes.
        metric: The episode key to read (a bool counts as 0/1).
        seeds: Seed indices to repeat a single-seed row under (the other row's, when
            pairing with it); ignored for a row with several seeds.
        stratum: A tag prefixed to every scene label ("1obj"), so rows of several strata
            (object counts) pool without their scene seeds colliding.

    Returns:
        The observations with labels `agent_seed` (the seed index) and `scene_seed`.
    """
    spread = sorted(set(seeds)) if seeds is not None and len(row) == 1 else None
    values: list[float] = []
    seed_labels: list[int] = []
    scenes: list[Any] = []
    for k, episodes in sorted(row.items()):
        for label in spread if spread else [k]:
            for e in episodes:
                values.append(math.nan if e[metric] is None else float(e[metric]))
                seed_labels.append(int(label))
                scenes.append(int(e["seed"]) if stratum is None else f"{stratum}:{e['seed']}")
    return Observations(np.asarray(values, np.float64),
                        {"agent_seed": np.asarray(seed_labels, np.int64),
                         "scene_seed": np.asarray(scenes) if scenes else np.zeros(0, np.int64)},
                        metric)  # fmt: skip


def concat(parts: Sequence[Observations]) -> Observations:
    """Several observation tables of one metric as one (strata pooled)."""
    if not parts:
        raise ValueError("concat needs at least one observation table")
    labels = {k: np.concatenate([p.labels[k] for p in parts]) for k in parts[0].labels}
    return Observations(np.concatenate([p.values for p in parts]), labels, parts[0].metric)


def estimate(row: Row, metric: str, *, bounds: tuple[float, float] | None = None) -> Estimate:
    """`metric`'s mean over the row's rollouts, its 95% interval clustered at the seed.

    Args:
        row: Seed index -> episodes.
        metric: The episode key.
        bounds: The range the metric lies in ((0, 1) for success): the interval stays in it.
    """
    return estimate_mean(observations(row, metric), DESIGN, method=METHOD, bounds=bounds)


def compare_rows(first: Row, second: Row, *, metric: str, compare: str) -> Difference:
    """first - second on `metric`, paired on (seed index, scene seed), clustered at the seed.

    A single-seed row is paired with every seed of the other (see the module doc). With
    fewer than 2 seeds holding a matched pair the difference has no interval or p (its note
    says so); a family counts such a test as p = 1.

    Args:
        first: The row whose mean comes first.
        second: The row subtracted.
        metric: The episode key compared.
        compare: The comparison's name ("solv_finetuned - solv_pretrained").
    """
    seeds = set(first) | set(second)
    a = observations(first, metric, seeds=seeds)
    b = observations(second, metric, seeds=seeds)
    return paired_difference(a, b, DESIGN, compare=compare, method=METHOD)


def pooled_compare(
    strata: Sequence[tuple[str, Row, Row]], *, metric: str, compare: str
) -> Difference:
    """first - second pooled over strata (object counts): every (stratum, scene) a unit.

    Args:
        strata: (tag, first row, second row) per stratum; seed indices cluster across strata
            (seed k's rollouts of every stratum form one cluster).
        metric: The episode key compared.
        compare: The comparison's name.
    """
    firsts, seconds = [], []
    for tag, first, second in strata:
        seeds = set(first) | set(second)
        firsts.append(observations(first, metric, seeds=seeds, stratum=tag))
        seconds.append(observations(second, metric, seeds=seeds, stratum=tag))
    return paired_difference(concat(firsts), concat(seconds), DESIGN, compare=compare, method=METHOD)


def family_rows(family: Family, meta: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Each test of `family` as a report row, with the family's adjusted figures.

    Args:
        family: The table's family (its tests in table order).
        meta: One dict per test (the rows compared, the split), merged into its row.

    Returns:
        Per test: `meta`, the test's JSON (`Difference.to_json`: estimate, low, high, p, se,
        df, n_clusters, n_units (pairs), mean_first, mean_second, p_permutation, note) and
        `p_adjusted`, `low_adjusted`, `high_adjusted`, `confidence_adjusted`, `resolved`
        (only from `Family.adjust`), `family` (its name) and `test` (how it was tested).
    """
    result = family.adjust()
    out = []
    for extra, adjusted in zip(meta, result.tests, strict=True):
        out.append({**extra, **adjusted.test.to_json(), "p_adjusted": _finite(adjusted.p_adjusted),
                    "low_adjusted": _finite(adjusted.low), "high_adjusted": _finite(adjusted.high),
                    "confidence_adjusted": adjusted.confidence, "resolved": adjusted.resolved,
                    "family": family.name, "test": TEST})  # fmt: skip
    return out


def family_doc(family: Family) -> dict[str, Any]:
    """The family's name, size, correction, level and adjusted confidence, for the report."""
    result = family.adjust()
    confidence = result.tests[0].confidence if result.tests else math.nan
    return {"name": family.name, "size": family.size, "correction": family.correction,
            "alpha": family.alpha, "confidence_adjusted": _finite(confidence)}  # fmt: skip


def resolved(row: Mapping[str, Any]) -> bool:
    """Whether a comparison row is resolved: its family's adjusted p < alpha and its adjusted
    interval excludes 0 (`analysis.stats.Family.adjust`; never recomputed here)."""
    return bool(row.get("resolved"))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def design_counts(rows: Iterable[Row]) -> tuple[int, int, int]:
    """(most seeds of a row, fewest and most scenes per seed) over the rows given."""
    rows = list(rows)
    seeds = [len(r) for r in rows]
    scenes = [len(eps) for r in rows for eps in r.values()]
    rows_seeds = max(seeds) if seeds else 0
    return rows_seeds, min(scenes) if scenes else 0, max(scenes) if scenes else 0
