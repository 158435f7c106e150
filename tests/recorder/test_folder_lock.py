"""The folder lock: one writing process per folder, gone with its holder, even a SIGKILLed one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from recorder.errors import FolderLockedError
from recorder.folder_lock import LOCK_NAME, FolderLock, is_lock_file
from recorder.run import RunWriter
from tests.faults import hold


def _holder(folder: Path) -> subprocess.Popen[str]:
    code = ("import sys, time; from recorder.folder_lock import FolderLock; "
            f"lock = FolderLock.of_folder({str(folder)!r}); print('ready', flush=True); time.sleep(600)")
    return hold([code])


def test_a_second_process_is_refused_naming_the_holder_and_a_sigkill_frees_the_folder(tmp_path: Path) -> None:
    proc = _holder(tmp_path)
    try:
        with pytest.raises(FolderLockedError) as err:
            FolderLock.of_folder(tmp_path)
        message = str(err.value)
        assert f"pid {proc.pid}" in message and str(tmp_path) in message and "\n" not in message
        with pytest.raises(FolderLockedError, match=f"pid {proc.pid}"):
            RunWriter(tmp_path, {"task": "pour"})
        assert os.listdir(tmp_path) == [LOCK_NAME], "a refused writer wrote nothing"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert (tmp_path / LOCK_NAME).exists(), "a SIGKILL leaves the lock file ..."
    with FolderLock.of_folder(tmp_path):  # ... but no lock: the kernel dropped it with the process
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"
    assert not (tmp_path / LOCK_NAME).exists(), "released: the lock file is removed"


def test_the_lock_is_reentrant_in_one_process_and_ends_with_the_last_holder(tmp_path: Path) -> None:
    outer = FolderLock.of_folder(tmp_path)
    inner = FolderLock.of_folder(tmp_path)
    inner.close()
    inner.close()  # safe twice, and not a second release
    assert (tmp_path / LOCK_NAME).exists()
    outer.close()
    assert not (tmp_path / LOCK_NAME).exists()
    out = tmp_path / "model.pt"
    with FolderLock.of_output(out) as lock:
        assert lock.path.name == ".model.pt.rolldeck.lock" and is_lock_file(lock.path.name)
    assert not is_lock_file("episode_0000.mcap")


def test_a_writer_that_is_closed_or_garbage_releases_its_folder(tmp_path: Path) -> None:
    def other_process_locks(folder: Path) -> bool:
        code = f"from recorder.folder_lock import FolderLock; FolderLock.of_folder({str(folder)!r})"
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60).returncode == 0

    run = RunWriter(tmp_path / "a", {"task": "pour"})
    assert not other_process_locks(tmp_path / "a")
    run.close()
    assert other_process_locks(tmp_path / "a")
    RunWriter(tmp_path / "b", {"task": "pour"})  # dropped at once: its lock with it
    assert other_process_locks(tmp_path / "b")


def test_a_lock_file_that_is_a_link_is_never_followed(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / LOCK_NAME).symlink_to(victim)
    with pytest.raises(OSError, match="rolldeck.lock"):
        FolderLock.of_folder(tmp_path / "run")
    assert victim.read_text() == "keep me"
