"""Training runs as MCAP: one JSON message per epoch on `/train/epoch`.

A training run is recorded like an episode so that reports and the viewer plot its
curves from a file: metadata `rolldeck.training_run` (model, config, data hash, seed),
then per epoch a JSON object {"epoch": e, "train/loss": ..., "val/loss": ..., ...} with
log_time = epoch x 1e9 ns (time base: epochs, not simulation). Written as
`<name>.mcap.partial` and renamed on `finish`, like episodes: the `.partial` is created new
(`recorder.safe_files.create_fresh`, never through a link), and a write error (a full disk)
names it and removes it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from recorder.errors import WriterStateError
from recorder.safe_files import create_fresh

TRAINING_METADATA = "rolldeck.training_run"
EPOCH_TOPIC = "/train/epoch"
EPOCH_NS = 1_000_000_000
"""log_time of epoch e is e x EPOCH_NS."""
_SCHEMA = json.dumps({"type": "object", "title": "rolldeck.TrainingEpoch",
                      "additionalProperties": {"type": ["number", "null"]}}).encode()


class JsonRunWriter:
    """An MCAP of JSON messages on one topic, with facts as metadata; written as
    `<name>.mcap.partial` and renamed on `finish`. A context manager, `close` safe twice.

    Args:
        path: Final `.mcap` path.
        metadata: Name of the metadata record holding `meta` (values JSON-encoded).
        meta: Facts of the run, JSON-serialisable.
        topic: The messages' topic.
        schema: (title, JSON schema bytes) of the messages.

    Raises:
        OSError: The file cannot be created or written (`filename` names it; it is removed).
    """

    def __init__(self, path: str | os.PathLike[str], metadata: str, meta: dict[str, Any], topic: str,
                 schema: tuple[str, bytes]) -> None:
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = create_fresh(self.partial_path)
        try:
            self._writer: Writer | None = Writer(self._stream, compression=CompressionType.ZSTD,
                                                 enable_data_crcs=True)
            self._writer.start(profile="", library="rolldeck")
            self._writer.add_metadata(metadata, {k: json.dumps(v) for k, v in meta.items()})
            schema_id = self._writer.register_schema(schema[0], "jsonschema", schema[1])
            self._channel = self._writer.register_channel(topic, "json", schema_id)
            self._stream.flush()  # a full disk or read-only folder fails here, not at the first epoch
        except BaseException:
            self._stream.discard()
            raise

    def __enter__(self) -> JsonRunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _add(self, t: int, doc: dict[str, Any]) -> None:
        """Writes one message at log time `t` and flushes it to the file."""
        if self._writer is None:
            raise WriterStateError(f"{self.partial_path}: {type(self).__name__} is closed")
        self._writer.add_message(self._channel, t, json.dumps(doc).encode(), t)
        self._stream.flush()

    def finish(self) -> Path:
        """Closes the file under its final name.

        Raises:
            WriterStateError: Already closed.
            OSError: The file cannot be written (it is removed) or renamed.
        """
        if self._writer is None:
            raise WriterStateError(f"{self.partial_path}: {type(self).__name__} is closed")
        self._close()
        os.replace(self.partial_path, self.path)
        return self.path

    def close(self) -> None:
        """Closes without renaming (the run stays `.partial`)."""
        self._close()

    def _close(self) -> None:
        """Completes and closes the file; one whose writing failed is removed instead."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        if self._stream.failed:  # reported where it failed
            self._stream.discard()
            return
        try:
            writer.finish()
            self._stream.close()
        except BaseException:
            self._stream.discard()
            raise


class TrainingRunWriter(JsonRunWriter):
    """Writes a training run's per-epoch metrics.

    Args:
        path: Final `.mcap` path.
        meta: Facts of the run (model name, config, data hash, seed), JSON-serialisable.
    """

    def __init__(self, path: str | os.PathLike[str], meta: dict[str, Any]) -> None:
        super().__init__(path, TRAINING_METADATA, meta, EPOCH_TOPIC, ("rolldeck.TrainingEpoch", _SCHEMA))

    def log(self, epoch: int, metrics: dict[str, float]) -> None:
        """Writes one epoch's metrics (NaN/inf are written as null)."""
        row: dict[str, float | None] = {"epoch": float(epoch)}
        for key, value in metrics.items():
            v = float(value)
            row[key] = v if math.isfinite(v) else None
        self._add(int(epoch) * EPOCH_NS, row)
