"""Reads training runs (`recorder.training_run`): their facts and per-epoch metrics."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from analysis.errors import AnalysisError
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
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            if TRAINING_METADATA not in meta:
                raise AnalysisError(f"{path}: not a rolldeck training run")
            facts = {k: json.loads(v) for k, v in meta[TRAINING_METADATA].items()}
            rows = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[EPOCH_TOPIC])]
    except (McapError, ValueError, OSError) as err:
        raise AnalysisError(f"{path}: unreadable training run ({err})") from err
    return facts, rows
