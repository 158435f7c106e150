"""Outputs written all or nothing: a reader sees the old files or the new ones, never a mix.

`replace_folder` is for a folder that holds only one command's outputs (`report -o OUT`): the
new folder is built beside it and swapped in with one `renameat2(RENAME_EXCHANGE)` (Linux),
or two renames where the file system cannot exchange. `replace_files` is for outputs that
live among other files (a study's `results.json` and `report.html` in its experiment
folder): each file is written whole under a temporary name and renamed over the old one,
all renames after all writes, so only the instants between the renames can show a mix.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from pathlib import Path

from analysis.errors import AnalysisError

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _write(path: Path, content: str | bytes) -> None:
    data = content.encode("utf-8") if isinstance(content, str) else content
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _exchange(a: Path, b: Path) -> bool:
    """Swaps two paths atomically; False where the system cannot (then nothing moved)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def replace_folder(out: Path, files: dict[str, str | bytes]) -> None:
    """Makes `out` a folder holding exactly `files` (name -> content), atomically.

    Raises:
        AnalysisError: `out` is a file, or a folder holding other files than these names
            (it is not this output's own folder; nothing is moved or written then).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"{out}: exists and is not a folder")
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in files)
        if others:
            raise AnalysisError(f"{out}: holds other files ({', '.join(others[:3])}"
                                f"{', ...' if len(others) > 3 else ''}); choose a new folder for the output")  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    new = out.with_name(f".{out.name}.new-{os.getpid()}")
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir()
    try:
        for name, content in files.items():
            _write(new / name, content)
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    if not out.exists():
        os.rename(new, out)
    elif _exchange(new, out):
        shutil.rmtree(new)  # now the old folder
    else:
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.rename(out, old)
        os.rename(new, out)
        shutil.rmtree(old)


def replace_files(folder: Path, files: dict[str, str | bytes]) -> None:
    """Writes `files` (name -> content) into `folder` among its other files: all written under
    temporary names first, then each renamed over its old version."""
    folder = Path(folder)
    temps = {name: folder / f".{name}.{os.getpid()}.tmp" for name in files}
    try:
        for name, content in files.items():
            _write(temps[name], content)
    except BaseException:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
        raise
    for name, tmp in temps.items():
        os.replace(tmp, folder / name)
