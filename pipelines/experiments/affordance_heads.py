"""The affordances experiment's Algorithm-3 items, ACM heads and their predictions.

`write_pairs`: every split's items per mask family and part (`analysis.studies.affordance_pairs`).
`train_heads` (stage "heads"): the ACM per split, row and seed on the training items (the
validation items only monitored). `predict_heads` (stage "evaluate"): every head's
validation and test probabilities (`recorder.prediction_run`), from which the report tunes
thresholds on validation and scores test. `train_iteration_heads`: the same for the
slot-iterations ablation (after the evaluation began).
"""

from __future__ import annotations

import json
import pathlib
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from analysis.studies import affordance_pairs as pairs_lib
from analysis.studies.manifest import AFFORDANCES, AffordancesLayout
from pipelines.errors import PipelineError
from pipelines.experiments.affordance_splits import CAMERA
from pipelines.experiments.common import console
from pipelines.models.registry import load_checkpoint, read_checkpoint
from pipelines.training.affordance import SlotPairs, train_affordance
from pipelines.training.common import LoopConfig
from recorder.prediction_run import PredictionRunWriter
from recorder.records import AFFORDANCES as LABELS

if TYPE_CHECKING:
    from pipelines.experiments.affordances import AffordancesConfig


def done(path: pathlib.Path, epochs: int) -> bool:
    """Whether the checkpoint `path` exists and has trained `epochs` epochs."""
    return path.is_file() and int(read_checkpoint(path).get("epoch", 0)) >= epochs


def write_pairs(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout, splits: dict[str, Any]) -> None:
    """Every split's Algorithm-3 items per mask family and part (`analysis.studies.affordance_pairs`)."""
    annotated = {role: root / path for role, path in lay.annotated.items()}
    for split, parts in splits.items():
        _pairs_file(root / lay.pairs[split], cfg, parts, annotated, pairs_lib.FAMILIES)


def _pairs_file(path: pathlib.Path, cfg: AffordancesConfig, parts: dict[str, Any], annotated: dict[str, pathlib.Path],
                families: Any) -> None:
    if path.is_file():
        return
    doc: dict[str, Any] = {"labels": list(LABELS), "every": cfg.pair_every, "camera": CAMERA, "families": {}}
    for family in families:
        doc["families"][family] = {part: [
            {**item, "role": role}
            for role, name in entries
            for item in pairs_lib.episode_items(annotated[role] / name, CAMERA, cfg.pair_every, family,
                                                cfg.train_seed)]
            for part, entries in parts.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc) + "\n")


def _slot_pairs(vectors: np.ndarray, items: list[dict[str, Any]]) -> SlotPairs:
    return SlotPairs(vectors, np.array([it["target"] for it in items], np.float32), np.zeros(len(items), int),
                     np.array([it["kind"] for it in items]), np.zeros(len(items), int))


def train_heads(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout, cache: dict[Any, Any]) -> None:
    """Trains every missing (split, row, seed) head (an unfinished one restarts)."""
    annotated = {role: root / path for role, path in lay.annotated.items()}
    for split in AffordancesLayout.SPLITS:
        _train_heads(cfg, split, root / lay.pairs[split], annotated, _heads(root, lay.heads[split]), cache)


def predict_heads(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout, cache: dict[Any, Any]) -> None:
    """Every head's validation and test probabilities, one predictions file per split."""
    annotated = {role: root / path for role, path in lay.annotated.items()}
    for split in AffordancesLayout.SPLITS:
        _predict_heads(cfg, split, root / lay.pairs[split], root / lay.predictions[split], annotated,
                       _heads(root, lay.heads[split]), facts={"pairs": lay.pairs[split]}, cache=cache)


def _heads(root: pathlib.Path, rows: dict[str, dict[int, str]]) -> dict[str, dict[int, pathlib.Path]]:
    return {row: {k: root / p for k, p in seeds.items()} for row, seeds in rows.items()}


def train_iteration_heads(root: pathlib.Path, cfg: AffordancesConfig, lay: AffordancesLayout,
                          splits: dict[str, Any]) -> None:
    """The slot-iterations ablation: per binding-iteration count, the video run annotated
    by SOLV with that many iterations, its video-split pairs and SOLV's rows' heads."""
    from pipelines.experiments.affordance_slots import RowEncoders, annotate_run

    models = {name: root / path for name, path in lay.models.items()}
    for n, files in sorted(lay.iterations.items()):
        run_dir = root / files["annotated"]
        if not (root / files["predictions"]).is_file():
            annotate_run(root / lay.runs["video"], run_dir, RowEncoders(CAMERA, models, iterations=n, solv_only=True),
                         experiment=AFFORDANCES)
        _pairs_file(root / files["pairs"], cfg, splits["video"], {"video": run_dir}, ("solv",))
        heads, cache = _heads(root, files["heads"]), {}
        _train_heads(cfg, "video", root / files["pairs"], {"video": run_dir}, heads, cache)
        _predict_heads(cfg, "video", root / files["pairs"], root / files["predictions"], {"video": run_dir}, heads,
                       facts={"pairs": files["pairs"], "iterations": n}, cache=cache)


def _row_data(split: str, pairs_path: pathlib.Path, annotated: dict[str, pathlib.Path], row: str,
              cache: dict[Any, Any]) -> dict[str, SlotPairs]:
    """A row's items (train, val, test) with their vectors from the annotated recordings."""
    key = (str(pairs_path), str(annotated), row)
    if key not in cache:
        items = json.loads(pairs_path.read_text())["families"][pairs_lib.ROW_FAMILY[row]]
        data = {part: _slot_pairs(pairs_lib.item_vectors(annotated, items[part], row), items[part]) for part in items}
        if min(len(d.slots) for d in data.values()) < 2:
            raise PipelineError(f"{split}: too few Algorithm-3 items for {row} "
                                f"({', '.join(f'{p} {len(d.slots)}' for p, d in data.items())})")
        cache[key] = data
    return cache[key]


def _train_heads(cfg: AffordancesConfig, split: str, pairs_path: pathlib.Path, annotated: dict[str, pathlib.Path],
                 heads: dict[str, dict[int, pathlib.Path]], cache: dict[Any, Any]) -> None:
    """Trains the heads of `heads` (row -> seed -> checkpoint) on one pairs file (each one
    skipped when finished)."""
    for row, seeds in heads.items():
        if all(done(seeds[seed], cfg.head_epochs) for seed in range(cfg.seeds)):
            continue
        data = _row_data(split, pairs_path, annotated, row, cache)
        for seed in range(cfg.seeds):
            out = seeds[seed]
            if not done(out, cfg.head_epochs):
                out.unlink(missing_ok=True)
                train_affordance(data["train"], data["val"], out=out, data_hash=f"{split}:{row}",
                                 loop=LoopConfig(epochs=cfg.head_epochs, batch_size=18, warmup=100, seed=seed))
        console.print(f"heads {pairs_path.stem.removeprefix('pairs_')}/{row}: {cfg.seeds} seed(s)")


def _predict_heads(cfg: AffordancesConfig, split: str, pairs_path: pathlib.Path, predictions: pathlib.Path,
                   annotated: dict[str, pathlib.Path], heads: dict[str, dict[int, pathlib.Path]], *,
                   facts: dict[str, Any], cache: dict[Any, Any]) -> None:
    """Writes the validation and test probabilities of the trained `heads` on one pairs file
    to `predictions` (skipped when it exists)."""
    if predictions.is_file():
        return
    rows = list(heads)
    with PredictionRunWriter(predictions, {**facts, "split": split, "labels": list(LABELS), "rows": rows,
                                           "seeds": cfg.seeds}) as writer:
        for row in rows:
            data = _row_data(split, pairs_path, annotated, row, cache)
            for seed in range(cfg.seeds):
                head, _ = load_checkpoint(heads[row][seed], expect="affordance")
                head.eval()
                with torch.no_grad():
                    for part in ("val", "test"):
                        probs = head(torch.from_numpy(data[part].slots)).probabilities.numpy()
                        writer.log(row, seed, part, probs.tolist())
        writer.finish()
