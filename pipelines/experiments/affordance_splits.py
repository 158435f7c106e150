"""The affordances experiment's splits, and every set its figures must not call held out.

`write_splits`: the episodes of every split part (`datasets/splits.json`): the video run's
episodes cut test | validation | train at random (seeded by `train_seed`); the object split
trains and validates on set A's kinds (`runs/kinds_a`) and tests on set B's (`runs/kinds_b`).

`record_selection`: the folder's registration (`analysis.studies.registration`) lists the
validation episodes (they choose each head's decision thresholds) and the episodes whose
scenes an earlier session chose an encoder setting on (`HISTORY`), so that no figure on them
is quoted as held out. `evaluated_before`: a folder evaluated before registrations existed.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.replay import open_run
from analysis.studies.manifest import AffordancesLayout
from analysis.studies.registration import Registration
from pipelines.errors import PipelineError

if TYPE_CHECKING:
    from pipelines.experiments.affordances import AffordancesConfig

CAMERA = "close"
ROLES = ("video", "kinds_a", "kinds_b")
"""The recorded runs: the video split's episodes (every kind), the object split's sets A and B."""


def write_splits(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout) -> dict[str, Any]:
    """The episodes (role, file name) of every split part; written once, then read back."""
    path = root / lay.splits
    if path.is_file():
        return json.loads(path.read_text())
    files = {role: [p.name for p in open_run(root / lay.runs[role]).episode_paths] for role in ROLES}
    for role, n in zip(ROLES, cfg.episodes, strict=True):
        if len(files[role]) != n:
            raise PipelineError(f"{lay.runs[role]}: {len(files[role])} episodes, expected {n}")
    rng = np.random.default_rng(cfg.train_seed)
    video = {part: sorted(files["video"][i] for i in idx) for part, idx in
             _video_parts(rng, len(files["video"]), cfg.val_fraction, cfg.test_fraction).items()}
    kinds_a = [files["kinds_a"][int(i)] for i in rng.permutation(len(files["kinds_a"]))]
    n_val_a = max(1, round(cfg.val_fraction * len(kinds_a)))
    doc = {
        "video": video,
        "object": {"val": sorted(kinds_a[:n_val_a]), "train": sorted(kinds_a[n_val_a:]),
                   "test": sorted(files["kinds_b"])},
    }
    doc = {split: {part: [[_role(split, part), f] for f in names] for part, names in parts.items()}
           for split, parts in doc.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def _video_parts(rng: np.random.Generator, n: int, val_fraction: float, test_fraction: float) -> dict[str, list[int]]:
    """Episode indices of the video run's test, validation and training parts (the first
    draw of `rng`: a permutation of the episodes, cut test | validation | train)."""
    order = [int(i) for i in rng.permutation(n)]
    n_test, n_val = max(1, round(test_fraction * n)), max(1, round(val_fraction * n))
    return {"test": order[:n_test], "val": order[n_test:n_test + n_val], "train": order[n_test + n_val:]}


def _role(split: str, part: str) -> str:
    if split == "video":
        return "video"
    return "kinds_b" if part == "test" else "kinds_a"


# -- what chose anything ------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PastChoice:
    """A choice made in an earlier session on `act` scenes (split "train", the video run's).

    Attributes:
        scenes: The scenes, in words.
        chose: What was chosen on them.
        seeds: Their scene seeds.
    """

    scenes: str
    chose: str
    seeds: frozenset[int]


def _earlier_seeds(part: str) -> frozenset[int]:
    """Scene seeds of one part of the video split of the full preset's earlier runs (60 episodes
    from seed 40000, train_seed 0, validation 0.15, test 0.2)."""
    parts = _video_parts(np.random.default_rng(0), 60, 0.15, 0.2)
    return frozenset(40_000 + i for i in parts[part])


HISTORY: tuple[PastChoice, ...] = (
    PastChoice("the video validation episodes of the full preset's earlier runs", "colour_join and min_piece "
               "of the spatial binder", _earlier_seeds("val")),
    PastChoice("the video test episodes of the full preset's earlier runs", "hue_join of the spatial binder "
               "(added after a bowl split in those test episodes)", _earlier_seeds("test")),
    PastChoice("20 fresh act episodes from seed 47000 (bench/solv_segmentation_bench.py)",
               "the colour and hue joins, judged on them", frozenset(range(47_000, 47_020))),
    PastChoice("20 fresh act episodes from seed 48000 (bench/solv_segmentation_bench.py)",
               "hue_join, judged on them", frozenset(range(48_000, 48_020))),
)
"""Choices of the preset's encoder settings made on particular scenes (the config's docstring):
a folder whose episodes share those scenes records them as used for selection."""


def record_selection(reg: Registration, root: pathlib.Path, lay: AffordancesLayout, splits: dict[str, Any]) -> None:
    """Records in the registration every set this folder's figures must not call held out:
    the validation episodes (they choose each head's decision thresholds) and the episodes
    whose scenes an earlier choice was made on (`HISTORY`). Items are episode files relative
    to the folder (`runs/video/episode_0003.mcap`)."""
    val = [f"{lay.runs[role]}/{name}" for split in splits.values() for role, name in split["val"]]
    reg.used_for_selection("validation episodes", "decision thresholds per head", items=val)
    manifest = open_run(root / lay.runs["video"]).manifest or {}
    seeds = {str(e["file"]): int(e["seed"]) for e in manifest.get("episodes") or [] if "seed" in e}
    for past in HISTORY:
        items = [f"{lay.runs['video']}/{name}" for name, seed in sorted(seeds.items()) if seed in past.seeds]
        if items:
            reg.used_for_selection(f"episodes of the scenes of {past.scenes}", past.chose, items=items)
