"""Reads training runs (`recorder.training_run`): their facts and per-epoch metrics."""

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


def read_training_run(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, float | None]]]:
    """Returns (facts, one metrics dict per epoch in order) of a training-run MCAP file.

    Raises:
        AnalysisError: Missing file, not an MCAP, or not a training run.
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"{path}: no such training run file")
    try:
        with McapIndex.open(path, allow_recovery=path.name.endswith(".partial")) as index:
            meta = index.metadata
            if TRAINING_METADATA not in meta:
                raise AnalysisError(f"{path}: not a rolldeck training run")
            facts = {k: json.loads(v) for k, v in meta[TRAINING_METADATA].items()}
            epochs = index.iter_messages(index.channel_index(EPOCH_TOPIC))
            rows = [json.loads(data) for _, data in epochs]
    except (RecorderError, *DECODE_ERRORS, OSError) as err:
        reason = str(err).removeprefix(f"{path}: ")
        raise AnalysisError(f"{path}: unreadable training run ({reason})") from err
    return facts, rows


def read_prediction_run(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Returns (facts, every message in order) of a prediction-run MCAP file
    (`recorder.prediction_run`).

    Raises:
        AnalysisError: Missing file, not an MCAP, or not a prediction run.
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"{path}: no such prediction run file")
    try:
        with McapIndex.open(path) as index:
            meta = index.metadata
            if PREDICTION_METADATA not in meta:
                raise AnalysisError(f"{path}: not a rolldeck prediction run")
            facts = {k: json.loads(v) for k, v in meta[PREDICTION_METADATA].items()}
            rows = [json.loads(data) for _, data in index.iter_messages(index.channel_index(PREDICTIONS_TOPIC))]
    except (RecorderError, *DECODE_ERRORS, OSError) as err:
        reason = str(err).removeprefix(f"{path}: ")
        raise AnalysisError(f"{path}: unreadable prediction run ({reason})") from err
    return facts, rows
