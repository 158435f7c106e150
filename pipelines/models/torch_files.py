"""Torch files, read and written safely: the one guard around `torch.load`, and atomic writes.

Reading never unpickles code: `torch.load(weights_only=True)` rebuilds tensors and plain
containers only, and refuses any other global a file names. Writing goes to a new file beside
the target (created exclusively, never through a symbolic link) renamed over it, so a reader
sees the old file or the whole new one.
"""

from __future__ import annotations

import os
import pathlib
import secrets
from collections.abc import Callable
from typing import IO, Any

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


def replace_file(path: str | os.PathLike[str], write: Callable[[IO[bytes]], object]) -> pathlib.Path:
    """Writes a file through `write(f)` into a new temp file beside `path`, then renames it
    over `path` (a link at `path` is replaced, not followed); returns `path`.

    Raises:
        OSError: The folder is not writable (the temp file is removed).
    """
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def save_tensors(path: str | os.PathLike[str], payload: Any) -> pathlib.Path:
    """`torch.save` of `payload` (tensors and plain containers, what `load_tensors` reads)
    through `replace_file`; returns `path`."""
    return replace_file(path, lambda f: torch.save(payload, f))
