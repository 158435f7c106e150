"""Held-out predictions as MCAP: one JSON message per head and evaluation part on `/eval/predictions`.

An experiment that scores trained heads on fixed items (the affordance study's Algorithm-3
pairs) records what each head predicted, so that its tables are recomputed from files:
metadata `rolldeck.prediction_run` (what the items are, where they are listed), then per
(row, seed, part) a JSON object {"row": ..., "seed": k, "part": "val" | "test",
"probabilities": [[p, ...] per item]} in the item order of the list the metadata names.
Written as `<name>.mcap.partial` and renamed on `finish`, like episodes.
"""

from __future__ import annotations

import json
import os
from typing import Any

from recorder.training_run import JsonRunWriter

PREDICTION_METADATA = "rolldeck.prediction_run"
PREDICTIONS_TOPIC = "/eval/predictions"
_SCHEMA = json.dumps({"type": "object", "title": "rolldeck.Predictions",
                      "properties": {"row": {"type": "string"}, "seed": {"type": "integer"},
                                     "part": {"type": "string"},
                                     "probabilities": {"type": "array", "items": {"type": "array"}}}}).encode()


class PredictionRunWriter(JsonRunWriter):
    """Writes heads' predictions.

    Args:
        path: Final `.mcap` path.
        meta: Facts of the items (labels, the pairs file), JSON-serialisable.
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict[str, Any]) -> None:
        super().__init__(path, PREDICTION_METADATA, meta, PREDICTIONS_TOPIC, ("rolldeck.Predictions", _SCHEMA))
        self._count = 0

    def log(self, row: str, seed: int, part: str, probabilities: list[list[float]]) -> None:
        """Writes one head's probabilities on one part (item order of the listed items)."""
        self._add(self._count, {"row": row, "seed": int(seed), "part": part,
                                "probabilities": [[round(float(p), 6) for p in item] for item in probabilities]})
        self._count += 1
