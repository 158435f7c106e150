"""latent-control's statistics on the layer (`analysis.stats`): the design, the comparison
family and the tests of the pre-registered hypotheses (see `analysis.studies.latent_control`).

Rows are {seed index: episodes} per object count (`analysis.studies.paired.Row`). Every
comparison of every object count is one family. A hypothesis "a - b" is tested on every
object count pooled: each (count, scene) of seed index k is a unit of cluster k.
"""

from __future__ import annotations

from typing import Any

from analysis.stats import Difference, Family
from analysis.studies.paired import Row, compare_rows, design_counts, pooled_compare
from analysis.studies.verdicts import MakeTest, design_sentence

COMPARISONS = (("random", "planner"), ("planner", "rl-latent"), ("rl-latent", "rl-oracle"),
               ("random", "rl-latent"), ("planner", "planner-oracle"), ("planner-oracle", "expert"))
"""(A, B) pairs tested per object count (difference = B - A)."""
METRICS: dict[str, tuple[float, float] | None] = {"success": (0.0, 1.0), "final_distance": None}
"""The compared metrics and the range each lies in (None: unbounded)."""


def comparisons(counts: dict[int, dict[str, Row]], correction: str) -> tuple[Family, list[dict[str, Any]]]:
    """`COMPARISONS` at every object count, on every metric: one family (and each test's row facts)."""
    tests, meta = [], []
    for n, rows in counts.items():
        for a, b in COMPARISONS:
            if a in rows and b in rows:
                for metric in METRICS:
                    tests.append(compare_rows(rows[b], rows[a], metric=metric, compare=f"{b} - {a} [{n} obj]"))
                    meta.append({"a": a, "b": b, "n_objects": n, "figure": metric})
    name = (f"latent-control comparisons ({len(COMPARISONS)} row pairs × {'/'.join(map(str, counts))} object(s), "
            f"{' + '.join(METRICS)})")
    return Family(name, tuple(tests), correction), meta


def design(counts: dict[int, dict[str, Row]]) -> dict[str, Any]:
    """The design in words, its counts from the rows."""
    seeds, low, high = design_counts([r for rows in counts.values() for r in rows.values()])
    scenes = f"{low}" if low == high else f"{low}–{high}"
    text = design_sentence(
        unit="rollout (one scene of one seed of a row)",
        levels=[f"seed of the row ({seeds}, top: an agent's training seed, the planner's or random pushes' "
                "sampling seed)", f"scene ({scenes} per seed)"],
        extra="the expert is deterministic: its one run is paired with every seed of the other row")
    return {"unit": "rollout", "levels": ["agent_seed", "scene_seed"], "seeds": seeds, "scenes": [low, high],
            "text": text}


def hypothesis_tests(counts: dict[int, dict[str, Row]]) -> MakeTest:
    """The tests of hypotheses "a - b" on a metric, every object count pooled."""

    def make(compare: str, metric: str) -> Difference | None:
        parts = [p.strip() for p in compare.split(" - ")]
        strata = [(f"{n}obj", rows[parts[0]], rows[parts[1]]) for n, rows in counts.items()
                  if len(parts) == 2 and all(p in rows for p in parts)]
        if not strata or metric not in METRICS:
            return None
        return pooled_compare(strata, metric=metric, compare=compare)

    return make
