"""Files rolldeck writes: created new, never through a symbolic link, renamed into place.

Every writer of a run, experiment or output folder opens its files here: a temporary or
unfinished name (`.run.json.<pid>.tmp`, `episode_0000.mcap.partial`) is created with
`O_CREAT | O_EXCL | O_NOFOLLOW` after unlinking whatever a killed run left under that name
(an unlink removes a link itself, never its target), and the finished file is renamed over
its final name (a link there is replaced, not followed). A write error names the file it
failed on, so the command line can say which one in one line. Manifest file names come
from files rolldeck did not necessarily write; `inside` refuses those that leave their folder.
"""

from __future__ import annotations

import io
import os
import re
import shutil
from pathlib import Path, PurePosixPath

_NEW_FILE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
STALE_TEMP = re.compile(r"^\..+\.(?P<pid>\d+)\.tmp$")
"""Temporary files of `write_atomic` (`.<name>.<pid>.tmp`): stale once their pid is gone."""


class NamedWriter(io.BufferedWriter):
    """A buffered binary file whose write errors name it (`OSError.filename`).

    Attributes:
        path: The file.
        failed: A write, flush or close of it raised (its content is not to be trusted).
    """

    def __init__(self, fd: int, path: str | os.PathLike[str]) -> None:
        super().__init__(io.FileIO(fd, "wb", closefd=True))
        self.path = Path(path)
        self.failed = False

    def _named(self, err: OSError) -> OSError:
        self.failed = True
        if err.filename is not None:
            return err
        return OSError(err.errno, err.strerror, str(self.path))

    def write(self, data: bytes | bytearray | memoryview) -> int:  # type: ignore[override]
        """Writes `data` (an error names the file)."""
        try:
            return super().write(data)
        except OSError as err:
            raise self._named(err) from err

    def flush(self) -> None:
        """Flushes the buffer (an error names the file)."""
        try:
            super().flush()
        except OSError as err:
            raise self._named(err) from err

    def tell(self) -> int:
        """The write position (an error names the file)."""
        try:
            return super().tell()
        except OSError as err:
            raise self._named(err) from err

    def fsync(self) -> None:
        """Flushes and makes the content durable (an error names the file)."""
        self.flush()
        try:
            os.fsync(self.fileno())
        except OSError as err:
            raise self._named(err) from err

    def close(self) -> None:
        """Flushes and closes (an error names the file; the descriptor is closed even then)."""
        try:
            super().close()
        except OSError as err:
            raise self._named(err) from err

    def discard(self) -> None:
        """Closes without reporting errors and removes the file (a failed or abandoned output)."""
        try:
            super().close()
        except OSError:
            pass  # the write that failed was reported; this close only frees the descriptor
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


def create_fresh(path: str | os.PathLike[str], mode: int = 0o644) -> NamedWriter:
    """Opens a new file at a temporary or unfinished name for writing.

    Whatever is at `path` and is not a folder (a leftover of a killed run, or a planted
    link) is unlinked first; the new file is then created exclusively, so a link put there
    in between makes the open fail instead of writing through it. Use it only for names
    that are this writer's own (`.partial`, `.tmp`), never for a finished file.

    Raises:
        OSError: The file cannot be created (its `filename` is `path`).
    """
    path = Path(path)
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    return NamedWriter(os.open(path, _NEW_FILE_FLAGS, mode), path)


def temp_name(path: str | os.PathLike[str]) -> Path:
    """`.<name>.<pid>.tmp` beside `path`: this process's temporary name for it."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, durable: bool = True) -> Path:
    """Writes `data` to a fresh temporary file beside `path` and renames it over `path`.

    A reader sees the old file or the new one; a failure removes the temporary file and
    leaves the old one as it was; a link at `path` is replaced, not followed.

    Raises:
        OSError: The folder is not writable or the disk is full (`filename` names the file).
    """
    path = Path(path)
    tmp = temp_name(path)
    f = create_fresh(tmp)
    try:
        f.write(data.encode("utf-8") if isinstance(data, str) else data)
        if durable:
            f.fsync()
        f.close()
        os.replace(tmp, path)
    except BaseException:
        f.discard()
        raise
    return path


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Makes a rename in folder `path` durable (best effort: not every platform allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse to sync a folder; the rename itself stands
    finally:
        os.close(fd)


def inside(folder: str | os.PathLike[str], name: str, *, what: str = "file name") -> Path:
    """`folder / name` for a name read from a manifest, refused unless it stays in `folder`.

    Args:
        folder: The folder the manifest describes.
        name: The recorded name: relative, with no `..` part, and in a folder that
            resolves (links followed) inside `folder`. Whether the named entry itself is a
            link is for the caller to judge (a run refuses it as foreign).
        what: What the name is, for the message.

    Raises:
        ValueError: The name is empty, absolute or leaves the folder (the message is one
            line naming it).
    """
    parts = PurePosixPath(name).parts
    if not name or "\x00" in name or "\\" in name or name.startswith("/") or ".." in parts:
        raise ValueError(f"{what} {name[:80]!r} is not a relative path inside the folder")
    root = Path(folder).resolve()
    target = (root / name).parent.resolve()
    if target != root and root not in target.parents:
        raise ValueError(f"{what} {name[:80]!r} leads out of the folder (to {target})")
    return Path(folder) / name


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (another user's counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(folder: str | os.PathLike[str], pattern: re.Pattern[str]) -> list[Path]:
    """Removes the entries of `folder` whose name matches `pattern` (group `pid`) and whose
    process is gone: the temporary files and folders of killed runs. Links are unlinked,
    never followed. Returns what was removed."""
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        if match is None or pid_alive(int(match.group("pid"))):
            continue
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
        except OSError:
            continue  # someone else's, or already gone: not ours to insist on
        removed.append(Path(entry.path))
    return removed
