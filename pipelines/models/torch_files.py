"""Reading torch files safely: the one guard around `torch.load`."""

from __future__ import annotations

import pathlib
from typing import Any

import torch

from pipelines.errors import PipelineError


class CheckpointError(PipelineError, ValueError):
    """A checkpoint file is missing, not a checkpoint, or of another model or shape."""


def load_tensors(path: pathlib.Path, *, what: str) -> Any:
    """`torch.load` of tensors only (`weights_only`, on the CPU), failing in one line.

    Args:
        path: The file.
        what: What the file should be, for the message ("checkpoint", "torch state dict").

    Raises:
        CheckpointError: The file does not load.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 (torch raises many unrelated types for a bad file)
        raise CheckpointError(f"{path}: not a readable {what} ({type(err).__name__})") from err
