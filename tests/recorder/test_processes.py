"""`die_with_parent`: a worker goes with its parent's SIGKILL, and never starts orphaned."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from tests.faults import REPO_ROOT, gone_within

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")

_PARENT = """
import os, sys, time
from recorder.processes import die_with_parent
parent = os.getpid()
child = os.fork()
if child == 0:
    die_with_parent(parent)
    time.sleep(600)
    os._exit(0)
print(child, flush=True)
time.sleep(600)
"""


def test_a_worker_is_killed_with_its_parent() -> None:
    proc = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True, cwd=REPO_ROOT)
    assert proc.stdout is not None
    worker = int(proc.stdout.readline())
    try:
        os.kill(proc.pid, signal.SIGKILL)
        assert gone_within([worker], 5.0) is not None, "the worker outlived its parent"
    finally:
        proc.wait()
        try:
            os.kill(worker, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_worker_whose_parent_is_already_gone_exits() -> None:
    code = "from recorder.processes import die_with_parent; die_with_parent(1 << 30); print('running')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)
    assert proc.returncode == 1 and "running" not in proc.stdout


def _death_signal() -> int:
    import ctypes

    got = ctypes.c_int(0)
    ctypes.CDLL(None, use_errno=True).prctl(2, ctypes.byref(got), 0, 0, 0)  # PR_GET_PDEATHSIG
    return got.value


def test_worker_pools_workers_die_with_their_parent() -> None:
    import multiprocessing
    import signal

    from recorder.processes import worker_pool

    with worker_pool(1, multiprocessing.get_context("spawn")) as pool:
        assert pool.submit(_death_signal).result(timeout=60) == signal.SIGKILL
