"""One writer per folder: an exclusive `flock` on a lock file holding the writer's pid.

`record`, `annotate`, `experiment`, `train --out` and `report -o` each take the lock of
what they write before they write anything (`RunWriter` and the experiment folder lock the
folder itself, `.rolldeck.lock` inside it; a checkpoint or a report folder, which are
replaced whole, lock `.<name>.rolldeck.lock` beside them). A second writer is refused at
once, in one line naming the holder's pid. The lock belongs to the open file, so it dies
with the process: a SIGKILLed run leaves at most an unlocked lock file, never a stale lock.
Worker processes forked by the holder share its lock until they exit.

Within one process the lock is re-entrant (an experiment's stages open the same run
folders again); it is released, and its file removed, when the last holder closes. Readers
that list folders ignore lock files (`is_lock_file`).
"""

from __future__ import annotations

import fcntl
import os
import weakref
from pathlib import Path

from recorder.closing import Closing
from recorder.errors import FolderLockedError

LOCK_NAME = ".rolldeck.lock"
"""The lock file of a folder that is written in place (a run or experiment folder)."""
LOCK_SUFFIX = ".rolldeck.lock"

_OPEN_FLAGS = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
_held: dict[str, list[int]] = {}
"""Lock file (absolute path) -> [descriptor, holders] of the locks this process holds."""


def is_lock_file(name: str) -> bool:
    """Whether a folder entry's name is a rolldeck lock file (readers skip it)."""
    return name.endswith(LOCK_SUFFIX)


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return f"pid {text}" if text.isdigit() else "pid unknown"


def _acquire(lock_path: Path, what: str, other: str) -> int:
    """Opens and locks `lock_path`; returns its descriptor."""
    for _ in range(8):  # a holder that removed the file as we opened it: open the new one
        fd = os.open(lock_path, _OPEN_FLAGS, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise FolderLockedError(
                f"{what}: in use by another rolldeck process ({holder}); wait for it to finish "
                f"or choose another {other}") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)
    raise FolderLockedError(f"{what}: its lock file {lock_path} keeps changing; another rolldeck "
                            f"process is using it")


class FolderLock(Closing):
    """Holds the exclusive lock of a folder (or of one output in it) until `close`.

    Example:
        with FolderLock.of_folder(run_dir):
            ...  # nothing else writes run_dir meanwhile

    Args:
        lock_path: The lock file; its folder must exist.
        what: What is locked, for the refusal (the folder or the output).
        other: What the refusal suggests choosing instead ("folder", "output").

    Raises:
        FolderLockedError: Another process holds the lock.
        OSError: The lock file cannot be created (a read-only folder: `filename` names it).
    """

    def __init__(self, lock_path: str | os.PathLike[str], *, what: str | os.PathLike[str],
                 other: str = "folder") -> None:
        self.path = Path(os.path.abspath(lock_path))
        self._key = os.path.realpath(self.path.parent) + os.sep + self.path.name  # one entry per folder
        self._closed = False
        entry = _held.get(self._key)
        if entry is not None:
            entry[1] += 1
            return
        fd = _acquire(self.path, str(what), other)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass  # a full disk: the lock holds all the same, its holder is just not named
        _held[self._key] = [fd, 1]

    @classmethod
    def of_folder(cls, folder: str | os.PathLike[str]) -> FolderLock:
        """The lock of a folder written in place (`<folder>/.rolldeck.lock`); the folder must exist."""
        return cls(Path(folder) / LOCK_NAME, what=folder)

    @classmethod
    def of_output(cls, path: str | os.PathLike[str]) -> FolderLock:
        """The lock of an output replaced whole (`.<name>.rolldeck.lock` beside it)."""
        path = Path(path)
        return cls(path.with_name(f".{path.name}{LOCK_SUFFIX}"), what=path, other="output")

    def release_with(self, owner: object) -> FolderLock:
        """Also releases the lock when `owner` is garbage-collected (or at exit); returns self."""
        weakref.finalize(owner, self.close)
        return self

    def close(self) -> None:
        """Releases this hold; the last one unlocks and removes the lock file (safe twice)."""
        if self._closed:
            return
        self._closed = True
        entry = _held.get(self._key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _held[self._key]
        fd = entry[0]
        try:
            os.unlink(self.path)  # while still locked: a waiting opener then sees a new file
        except OSError:
            pass  # gone already, or a read-only folder now: the lock still ends with the descriptor
        os.close(fd)
