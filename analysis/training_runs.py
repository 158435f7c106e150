"""Reads training runs (`recorder.training_run`: facts and per-epoch metrics) and prediction
runs (`recorder.prediction_run`: facts and every head's predictions)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError
from analysis.mcap_index import McapIndex
from analysis.mcap_integrity import DECODE_ERRORS
from recorder.errors import RecorderError
from recorder.prediction_run import PREDICTION_METADATA, PREDICTIONS_TOPIC
from recorder.training_run import EPOCH_TOPIC, TRAINING_METADATA


def _read_json_run(path: str | os.PathLike[str], metadata: str, topic: str,
                   what: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(facts of `metadata`, every JSON message of `topic` in order) of a JSON-run MCAP file.

    Raises:
        AnalysisError: Missing file, not an MCAP, or not a `what`.
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"{path}: no such {what} file")
    try:
        with McapIndex.open(path, allow_recovery=path.name.endswith(".partial")) as index:
            meta = index.metadata
            if metadata not in meta:
                raise AnalysisError(f"{path}: not a rolldeck {what}")
            facts = {k: json.loads(v) for k, v in meta[metadata].items()}
            rows = [json.loads(data) for _, data in index.iter_messages(index.channel_index(topic))]
    except (RecorderError, *DECODE_ERRORS, OSError) as err:
        reason = str(err).removeprefix(f"{path}: ")
        raise AnalysisError(f"{path}: unreadable {what} ({reason})") from err
    return facts, rows


def read_training_run(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, float | None]]]:
    """Returns (facts, one metrics dict per epoch in order) of a training-run MCAP file.

    Raises:
        AnalysisError: Missing file, not an MCAP, or not a training run.
    """
    return _read_json_run(path, TRAINING_METADATA, EPOCH_TOPIC, "training run")


def read_prediction_run(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Returns (facts, every message in order) of a prediction-run MCAP file
    (`recorder.prediction_run`).

    Raises:
        AnalysisError: Missing file, not an MCAP, or not a prediction run.
    """
    return _read_json_run(path, PREDICTION_METADATA, PREDICTIONS_TOPIC, "prediction run")
