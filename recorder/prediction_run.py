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
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from recorder.errors import WriterStateError

PREDICTION_METADATA = "rolldeck.prediction_run"
PREDICTIONS_TOPIC = "/eval/predictions"
_SCHEMA = json.dumps({"type": "object", "title": "rolldeck.Predictions",
                      "properties": {"row": {"type": "string"}, "seed": {"type": "integer"},
                                     "part": {"type": "string"},
                                     "probabilities": {"type": "array", "items": {"type": "array"}}}}).encode()


class PredictionRunWriter:
    """Writes heads' predictions; a context manager, `close` safe twice.

    Args:
        path: Final `.mcap` path.
        meta: Facts of the items (labels, the pairs file), JSON-serialisable.
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.partial_path, "wb")  # noqa: SIM115 (closed in close)
        self._writer: Writer | None = Writer(self._stream, compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile="", library="rolldeck")
        self._writer.add_metadata(PREDICTION_METADATA, {k: json.dumps(v) for k, v in meta.items()})
        schema_id = self._writer.register_schema("rolldeck.Predictions", "jsonschema", _SCHEMA)
        self._channel = self._writer.register_channel(PREDICTIONS_TOPIC, "json", schema_id)
        self._count = 0

    def __enter__(self) -> PredictionRunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def log(self, row: str, seed: int, part: str, probabilities: list[list[float]]) -> None:
        """Writes one head's probabilities on one part (item order of the listed items)."""
        if self._writer is None:
            raise WriterStateError(f"{self.partial_path}: prediction run writer is closed")
        doc = {"row": row, "seed": int(seed), "part": part,
               "probabilities": [[round(float(p), 6) for p in item] for item in probabilities]}
        self._writer.add_message(self._channel, self._count, json.dumps(doc).encode(), self._count)
        self._count += 1

    def finish(self) -> Path:
        """Closes the file under its final name."""
        self._close()
        os.replace(self.partial_path, self.path)
        return self.path

    def close(self) -> None:
        """Closes without renaming (the run stays `.partial`)."""
        self._close()

    def _close(self) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._writer = None
            self._stream.close()
