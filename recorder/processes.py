"""Worker processes that die with their parent (every pool initializer calls `die_with_parent`).

A worker forked for a batch of episodes (or of evaluations) outliving a SIGKILLed parent
keeps writing files no manifest will list and races the next resume of its folder. Linux's
`PR_SET_PDEATHSIG` has the kernel send it SIGKILL when its parent exits; the parent's pid
is checked right after, as a parent that died before the request took effect sends nothing.
"""

from __future__ import annotations

import ctypes
import multiprocessing.context
import os
import signal
import sys
from concurrent import futures

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Makes this (worker) process get SIGKILL when its parent dies, and exits at once if
    its parent is no longer `parent` (the pid the parent passed down). Linux only; elsewhere
    a no-op.

    The signal follows the death of the thread that forked this process: fork workers from
    the main thread (as `concurrent.futures` does), whose end is the process's end.

    Raises:
        OSError: The kernel refused the request.
    """
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG): {os.strerror(err)}")
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def worker_pool(workers: int, context: multiprocessing.context.BaseContext) -> futures.ProcessPoolExecutor:
    """A process pool of `workers` workers started in `context`, each dying with this process
    (`die_with_parent`); for pools that need no initializer of their own."""
    return futures.ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=die_with_parent,
                                       initargs=(os.getpid(),))  # fmt: skip
