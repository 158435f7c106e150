"""Real faults for end-to-end tests: a full disk, a read-only folder, a second writer, a kill.

A full disk is a file-size limit (`RLIMIT_FSIZE` in the child, SIGXFSZ ignored so the write
fails with EFBIG instead of killing it). A read-only folder is a read-only bind mount in a
private mount namespace of the child (`unshare`, as root: the tests run as root, and root
ignores permission bits); where that is not possible, `chmod` for a non-root user, else a
file-size limit of 0 (`read_only_method` says which one ran).
"""

from __future__ import annotations

import functools
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = REPO_ROOT / "recordings"
CLI = [sys.executable, "-m", "pipelines.cli"]
ENV = {**os.environ, "RERUN_ANALYTICS": "off", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def _limit(size: int) -> Callable[[], None]:
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    return apply


def rolldeck(*args: str | os.PathLike[str], fsize: int | None = None,
             timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Runs the CLI; with `fsize`, no file it writes may grow past `fsize` bytes (a full disk)."""
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO_ROOT, env=ENV, preexec_fn=None if fsize is None else _limit(fsize))  # noqa: PLW1509


@functools.cache
def _can_bind_read_only() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            "mount --bind . . && mount -o remount,bind,ro ."],
                           capture_output=True, timeout=30, check=False, cwd=REPO_ROOT)
    return probe.returncode == 0


def read_only_method() -> str:
    """How `rolldeck_read_only` makes a folder read-only here: "bind-mount", "chmod" or "fsize=0"."""
    if _can_bind_read_only():
        return "bind-mount"
    return "chmod" if os.geteuid() != 0 else "fsize=0"


def rolldeck_read_only(folder: Path, *args: str | os.PathLike[str],
                       timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Runs the CLI with `folder` read-only for it (see `read_only_method`)."""
    method = read_only_method()
    argv = [*CLI, *map(str, args)]
    if method == "bind-mount":
        script = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" && shift && exec "$@"'
        argv = ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", str(folder), *argv]
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=ENV)
    if method == "chmod":
        mode = folder.stat().st_mode
        folder.chmod(0o555)
        try:
            return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=ENV)
        finally:
            folder.chmod(mode)
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=ENV,
                          preexec_fn=_limit(0))  # noqa: PLW1509


def start(*args: str | os.PathLike[str]) -> subprocess.Popen[str]:
    """Starts the CLI in the background (stderr kept, stdout dropped)."""
    return subprocess.Popen([*CLI, *map(str, args)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, cwd=REPO_ROOT, env=ENV)


def wait_for(cond: Callable[[], bool], timeout: float, *, every: float = 0.02,
             alive: subprocess.Popen[str] | None = None) -> bool:
    """Polls `cond` until it holds (True), `timeout` passes or `alive` exits (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        if alive is not None and alive.poll() is not None:
            return cond()
        time.sleep(every)
    return cond()


def one_line(stderr: str, *, progress: bool = False) -> str:
    """The only line of a refusal (asserts there is exactly one and no traceback); with
    `progress`, a progress bar's last state (a line with an ETA column) is not counted."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()
             and not (progress and " ETA " in line)]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, stderr
    return lines[0]


def error_line(stderr: str) -> str:
    """The command's only error line (`rolldeck CMD: error: ...`) among what it reported
    before failing (asserts there is exactly one and no traceback)."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.startswith("rolldeck ")]
    assert len(lines) == 1, stderr
    return lines[0]


def gone_within(pids: Sequence[int], timeout: float) -> float | None:
    """Seconds until every process of `pids` is gone (exited: a zombie counts as gone, its
    reaping is its parent's business), or None if one still runs after `timeout`."""
    import psutil

    start_time = time.monotonic()
    while time.monotonic() - start_time < timeout:
        running = 0
        for pid in pids:
            try:
                running += psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                pass
        if not running:
            return time.monotonic() - start_time
        time.sleep(0.005)
    return None


def hold(argv: Sequence[str]) -> subprocess.Popen[str]:
    """Starts a Python child running `argv` (code after `-c`) that prints "ready" once set."""
    proc = subprocess.Popen([sys.executable, "-c", *argv], stdout=subprocess.PIPE, text=True,
                            cwd=REPO_ROOT, env=ENV)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc
