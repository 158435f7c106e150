"""Outputs written all or nothing: a reader sees the old files or the new ones, never a mix.

`replace_folder` is for a folder that holds only one command's outputs (`report -o OUT`): the
new folder is built beside it and swapped in with one `renameat2(RENAME_EXCHANGE)` (Linux),
or two renames where the file system cannot exchange. `replace_files` is for outputs that
live among other files (a study's `results.json` and `report.html` in its experiment
folder): each file is written whole under a temporary name and renamed over the old one,
all renames after all writes, so only the instants between the renames can show a mix.
Every file is created new (`recorder.safe_files.create_fresh`: never through a link), a write
error names the file and leaves the old outputs whole, and `replace_folder` holds the
output's lock (`recorder.folder_lock`, `.<name>.rolldeck.lock` beside it) while it swaps, so a
second `report -o` of the same folder is refused instead of racing it.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from pathlib import Path

from analysis.errors import AnalysisError
from recorder.folder_lock import FolderLock, is_lock_file
from recorder.safe_files import create_fresh

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _write(path: Path, content: str | bytes) -> None:
    data = content.encode("utf-8") if isinstance(content, str) else content
    f = create_fresh(path)
    try:
        f.write(data)
        f.fsync()
        f.close()
    except BaseException:
        f.discard()
        raise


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
        AnalysisError: `out` is a file or a link, or a folder holding other files than these
            names (it is not this output's own folder; nothing is moved or written then).
        FolderLockedError: Another process is writing `out`.
        OSError: A file cannot be written (`filename` names it; the old folder stays whole).
    """
    out = Path(out)
    if out.is_symlink():
        raise AnalysisError(f"{out}: a symbolic link; name the output folder itself")
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"{out}: exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    with FolderLock.of_output(out):
        _replace_folder(out, files)


def _replace_folder(out: Path, files: dict[str, str | bytes]) -> None:
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in files and not is_lock_file(p.name))
        if others:
            raise AnalysisError(f"{out}: holds other files ({', '.join(others[:3])}"
                                f"{', ...' if len(others) > 3 else ''}); choose a new folder for the output")  # fmt: skip
    new = out.with_name(f".{out.name}.new-{os.getpid()}")
    _remove_leftover(new)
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
        _remove_leftover(old)
        os.rename(out, old)
        os.rename(new, out)
        shutil.rmtree(old)


def _remove_leftover(path: Path) -> None:
    """Removes what a killed run of this pid left at a temporary name (a link itself, never
    what it points to)."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def replace_files(folder: Path, files: dict[str, str | bytes]) -> None:
    """Writes `files` (name -> content) into `folder` among its other files: all written under
    temporary names first, then each renamed over its old version (a link there is replaced,
    not followed).

    Raises:
        OSError: A file cannot be written (`filename` names it; the old files stay whole).
    """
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
