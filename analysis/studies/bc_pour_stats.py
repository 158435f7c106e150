"""bc-pour's statistics on the layer (`analysis.stats`): the design, each row's intervals,
the comparison families and the tests of the pre-registered hypotheses.

Design: every row runs agent seeds 0..A-1, each on the same S evaluation scenes, with one
encoder seed per row. The unit of analysis is the rollout (one scene of one agent); the
random levels are the agent seed (top) and the scene within it. The encoder's own
seed-to-seed spread is not measured (one encoder seed: the ± is over agents).

Intervals: success and reward per row are the mean over rollouts with the cluster-robust t
interval at the agent level (`analysis.studies.paired.estimate`), on the logit scale within
(0, 1) for success and (0, 100) for reward, so they stay in range.

Pairing: agent seed k of two rows shares its training seed, the demos and the scenes, so
rows compare paired on (agent seed index, scene seed), clustered at the agent seed
(`analysis.studies.paired.compare_rows`).

Families: the main table's comparisons (every row against `REFERENCE`, on the training
split and every held-out split, success and reward) are one family, corrected together;
the fine-tuning pairs and the merge pairs are a family each.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from analysis.stats import Difference, Family
from analysis.studies.paired import (
    Row,
    compare_rows,
    design_counts,
    estimate,
    family_doc,
    family_rows,
)
from analysis.studies.verdicts import MakeTest, design_sentence

REFERENCE = "slots"
"""The row every other row is compared with (study A's design: 4 merged slots, what+where)."""
FINE_TUNING: tuple[tuple[str, str], ...] = (
    ("solv_pretrained", "solv_finetuned"),  # does fine-tuning on action videos help? (0.46 -> 0.61 in study A)
    ("solv_finetuned", "solv_oace"),
    ("solv_act", "solv_finetuned"),  # does pretraining without interaction add to action videos alone?
    ("solv_act", "solv_oace"),  # OAcE's slots against the spatial slots it maps
    ("solv_finetuned", "solv_oace_finetuned"),  # the same, on the fine-tuned binder
    ("solv_oace", "solv_oace_finetuned"),
)
"""(a, b) row pairs of the fine-tuning comparison (difference = b - a), where both ran."""
MERGE_PAIRS: tuple[tuple[str, str], ...] = (
    ("slots", "slots_occupied"),
    ("solv_finetuned", "solv_finetuned_occupied"),
    ("solv_oace_finetuned", "solv_oace_finetuned_occupied"),
)
"""(a, b) row pairs of the merge comparison: the same agents' recorded sets, merged by cosine
on the slot vectors (a) or by the "occupied" merge (b)."""
METRICS: dict[str, tuple[float, float]] = {"success": (0.0, 1.0), "reward": (0.0, 100.0)}
"""The compared metrics and the range each lies in (reward: % of the 12 spheres)."""
TRAIN = "train"
"""The split name of the main table (the training scene distribution)."""
PAIRING = ("Pairs: agent seed k of both rows (the same training seed, on the same demos) on the same scene "
           "seeds; intervals and tests cluster at the agent seed (cluster-robust t on agents − 1 df, with the "
           "exact sign-flip p over agents beside it).")  # fmt: skip


def rows_of(encoders: Sequence[Mapping[str, Any]]) -> dict[str, Row]:
    """Row name -> {agent seed: its episodes}."""
    return {e["name"]: {int(s["seed"]): s["episodes"] for s in e["seeds"]} for e in encoders}


def row_estimates(row: Row) -> dict[str, Any]:
    """{metric: its `Estimate` JSON} of one row (mean and interval clustered at the agent)."""
    return {m: estimate(row, m, bounds=bounds).to_json() for m, bounds in METRICS.items()}


def design(encoders: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The table's design in words, with its counts taken from the rows."""
    agents, low, high = design_counts(rows_of(encoders).values())
    scenes = f"{low}" if low == high else f"{low}–{high}"
    text = design_sentence(
        unit="rollout (one scene of one agent)",
        levels=[f"agent seed ({agents}, top)", f"scene ({scenes} per agent)"],
        extra="one encoder seed per row: the ± is over agents; the encoder's own seed-to-seed spread is not measured")
    return {"unit": "rollout", "levels": ["agent_seed", "scene_seed"], "agents": agents, "scenes": [low, high],
            "text": text, "pairing": PAIRING}  # fmt: skip


def _suffix(split: str) -> str:
    return "" if split == TRAIN else f" [{split}]"


def _pairs_family(name: str, by_split: Mapping[str, Mapping[str, Row]], pairs: Sequence[tuple[str, str, str]],
                  correction: str) -> tuple[Family, list[dict[str, Any]]]:
    """The family of (a, b, split) pairs (difference b - a), each on every metric."""
    tests: list[Difference] = []
    meta: list[dict[str, Any]] = []
    for a, b, split in pairs:
        rows = by_split[split]
        for metric in METRICS:
            tests.append(compare_rows(rows[b], rows[a], metric=metric, compare=f"{b} - {a}{_suffix(split)}"))
            meta.append({"a": a, "b": b, "split": split, "figure": metric})
    return Family(name, tuple(tests), correction), meta


def main_family_name(splits: Sequence[str]) -> str:
    """"bc-pour main table vs slots (train + ood splits, success + reward)"."""
    return (f"bc-pour main table vs {REFERENCE} ({' + '.join([TRAIN, *splits])} split{'s' if splits else ''}, "
            f"{' + '.join(METRICS)})")  # fmt: skip


def families(encoders: Sequence[Mapping[str, Any]], splits: Mapping[str, Sequence[Mapping[str, Any]]],
             correction: str) -> dict[str, Any]:
    """The comparison tables, each a family corrected as a whole.

    Args:
        encoders: The main table's rows (training split).
        splits: Held-out split -> its rows.
        correction: "holm" or "fdr_bh".

    Returns:
        `families` ({"main", "fine_tuning", "merge"}: name, size, correction, alpha,
        adjusted level), `comparisons` (the main family's training-split rows),
        `split_comparisons` (split -> that split's rows of the main family), `fine_tuning`
        and `merge_pairs` (rows: `analysis.studies.paired.family_rows`).
    """
    by_split = {TRAIN: rows_of(encoders), **{s: rows_of(rows) for s, rows in splits.items()}}
    main_pairs = [(REFERENCE, name, split) for split, rows in by_split.items() if REFERENCE in rows
                  for name in rows if name != REFERENCE]  # fmt: skip
    train = by_split[TRAIN]
    tables = {
        "main": _pairs_family(main_family_name(list(splits)), by_split, main_pairs, correction),
        "fine_tuning": _pairs_family("bc-pour fine-tuning pairs (SOLV rows, train split, success + reward)", by_split,
                                     [(a, b, TRAIN) for a, b in FINE_TUNING if a in train and b in train], correction),
        "merge": _pairs_family("bc-pour merge pairs (train split, success + reward)", by_split,
                               [(a, b, TRAIN) for a, b in MERGE_PAIRS if a in train and b in train], correction),
    }
    rows = {k: family_rows(f, meta) for k, (f, meta) in tables.items()}
    return {"families": {k: family_doc(f) for k, (f, _) in tables.items()},
            "comparisons": [r for r in rows["main"] if r["split"] == TRAIN],
            "split_comparisons": {s: [r for r in rows["main"] if r["split"] == s] for s in splits},
            "fine_tuning": rows["fine_tuning"], "merge_pairs": rows["merge"]}  # fmt: skip


def hypothesis_tests(encoders: Sequence[Mapping[str, Any]]) -> MakeTest:
    """The tests of hypotheses "a - b" on a metric, on the training split's rows."""
    rows = rows_of(encoders)

    def make(compare: str, metric: str) -> Difference | None:
        parts = [p.strip() for p in compare.split(" - ")]
        if len(parts) != 2 or metric not in METRICS or not all(p in rows for p in parts):
            return None
        return compare_rows(rows[parts[0]], rows[parts[1]], metric=metric, compare=compare)

    return make
