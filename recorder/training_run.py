"""Training runs as MCAP: one JSON message per epoch on `/train/epoch`.

A training run is recorded like an episode so that reports and the viewer plot its
curves from a file: metadata `rolldeck.training_run` (model, config, data hash, seed),
then per epoch a JSON object {"epoch": e, "train/loss": ..., "val/loss": ..., ...} with
log_time = epoch x 1e9 ns (time base: epochs, not simulation). Written as
`<name>.mcap.partial` and renamed on `finish`, like episodes.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from recorder.errors import WriterStateError

TRAINING_METADATA = "rolldeck.training_run"
EPOCH_TOPIC = "/train/epoch"
EPOCH_NS = 1_000_000_000
"""log_time of epoch e is e x EPOCH_NS."""
_SCHEMA = json.dumps({"type": "object", "title": "rolldeck.TrainingEpoch",
                      "additionalProperties": {"type": ["number", "null"]}}).encode()


class TrainingRunWriter:
    """Writes a training run's per-epoch metrics; a context manager, `close` safe twice.

    Args:
        path: Final `.mcap` path.
        meta: Facts of the run (model name, config, data hash, seed), JSON-serialisable.
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.partial_path, "wb")  # noqa: SIM115 (closed in close)
        self._writer: Writer | None = Writer(self._stream, compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._writer.start(profile="", library="rolldeck")
        self._writer.add_metadata(TRAINING_METADATA, {k: json.dumps(v) for k, v in meta.items()})
        schema_id = self._writer.register_schema("rolldeck.TrainingEpoch", "jsonschema", _SCHEMA)
        self._channel = self._writer.register_channel(EPOCH_TOPIC, "json", schema_id)

    def __enter__(self) -> TrainingRunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def log(self, epoch: int, metrics: dict[str, float]) -> None:
        """Writes one epoch's metrics (NaN/inf are written as null)."""
        if self._writer is None:
            raise WriterStateError(f"{self.partial_path}: training run writer is closed")
        row: dict[str, float | None] = {"epoch": float(epoch)}
        for key, value in metrics.items():
            v = float(value)
            row[key] = v if math.isfinite(v) else None
        t = int(epoch) * EPOCH_NS
        self._writer.add_message(self._channel, t, json.dumps(row).encode(), t)
        self._stream.flush()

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
