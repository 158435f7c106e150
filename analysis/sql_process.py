"""The parent's side of the SQL worker: one warm child process per interpreter, queries queued.

`ask` runs one request in the worker (`analysis.sql_worker`), started on first use and kept
for the next query. Callers queue on a lock. The worker gets `timeout_s` plus `GRACE_S`
seconds to answer (it interrupts DuckDB itself at `timeout_s`); past that, or when
anything goes wrong on the socket, it is killed (`SIGKILL`) and the next query starts a
fresh one. It is started by `subprocess` (fork and exec: a new interpreter, never a forked
copy of a process with threads) from a keeper thread that then waits for it, so it is
reaped as soon as it ends and its `PR_SET_PDEATHSIG` (tied to the thread that started it)
fires only when this process ends. It is killed at interpreter exit (`atexit`); a forked
child of this process starts its own. Replies are bounded (`sql_worker.MAX_RESULT_BYTES`)
and their Arrow data is validated before it is returned.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import pyarrow as pa

from analysis import sql_worker

GRACE_S = 1.0
"""Seconds past a query's time limit before the worker is killed."""
START_TIMEOUT_S = 60.0
"""Seconds a new worker may take to start (import DuckDB and pyarrow, warm up)."""
_MAX_HEADER_BYTES = 1 << 20
_SCRIPT = Path(sql_worker.__file__).resolve()
_ENV = {
    "ARROW_DEFAULT_MEMORY_POOL": "system",  # mimalloc reserves 1 GiB arenas: not under RLIMIT_AS
    "MALLOC_ARENA_MAX": "2",  # each thread's glibc arena reserves 64 MiB of address space
    "OMP_NUM_THREADS": "1",
}


class Reply(NamedTuple):
    """The worker's answer to one request.

    Attributes:
        kind: `"ok"`, or why not: `"error"` (`message` says why), `"stopped"` (time limit),
            `"memory"` (more than `sql_worker.QUERY_MEMORY`), `"rows"` (more than its
            `max_rows`), `"too big"` (more than `sql_worker.MAX_RESULT_BYTES`) or `"failed"`
            (the worker could not start or broke down; `message` says how).
        message: The error, as the worker (or this module) wrote it; not yet escaped.
        columns: Result column names (`"rows"` requests).
        table: The result (`"ok"` only).
    """

    kind: str
    message: str = ""
    columns: tuple[str, ...] = ()
    table: pa.Table | None = None


class _Worker:
    """One worker process and the socket to it."""

    def __init__(self) -> None:
        self.owner = os.getpid()
        self.sock, theirs = socket.socketpair()
        self._started = threading.Event()
        self._proc: subprocess.Popen[bytes] | None = None
        self._error: OSError | None = None
        self._keeper = threading.Thread(target=self._keep, args=(theirs,), name="rolldeck-sql-worker", daemon=True)
        self._keeper.start()
        self._started.wait()
        theirs.close()
        if self._proc is None:
            self.sock.close()
            raise self._error or OSError("the worker process could not be started")

    def _keep(self, theirs: socket.socket) -> None:
        """Starts the worker, then waits for it (this thread's end is its death signal)."""
        fd = theirs.fileno()
        argv = [sys.executable, "-P", str(_SCRIPT), str(fd), str(os.getpid())]
        try:
            self._proc = subprocess.Popen(argv, pass_fds=(fd,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, env={**os.environ, **_ENV})  # fmt: skip
        except OSError as err:
            self._error = err
        finally:
            self._started.set()
        if self._proc is not None:
            self._proc.wait()

    @property
    def pid(self) -> int:
        assert self._proc is not None  # set before __init__ returns
        return self._proc.pid

    def alive(self) -> bool:
        return self._keeper.is_alive()

    def stop(self) -> None:
        """Kills the worker and reaps it (waits at most a few seconds)."""
        if self._proc is not None and self._keeper.is_alive():
            self._proc.kill()
        self._keeper.join(5.0)

    def kill(self) -> None:
        """`stop`, and closes the socket (only with `_lock` held: a query may be using it)."""
        self.stop()
        self.sock.close()

    def ended(self) -> str:
        """How the worker ended (after its socket closed)."""
        self._keeper.join(2.0)
        code = None if self._proc is None else self._proc.returncode
        if code is None:
            return "it closed its socket"
        if code < 0:
            with contextlib.suppress(ValueError):
                return f"it was killed by {signal.Signals(-code).name}"
        return f"it exited with status {code}"


_lock = threading.Lock()
_worker: _Worker | None = None
_exiting = threading.Event()


def _reset_after_fork() -> None:
    """A forked child shares nothing with this process's worker: it starts its own."""
    global _lock, _worker
    _lock = threading.Lock()
    if _worker is not None:
        _worker.sock.close()  # this process's copy only
    _worker = None


os.register_at_fork(after_in_child=_reset_after_fork)


def _ready_worker() -> _Worker | Reply:
    """The warm worker, or a new one (a `"failed"` reply if it does not start)."""
    global _worker
    if _worker is not None and _worker.alive() and _worker.owner == os.getpid():
        return _worker
    if _worker is not None:
        _worker.kill()
        _worker = None
    try:
        worker = _Worker()
    except OSError as err:
        return Reply("failed", f"the SQL worker did not start: {err}")
    end = time.monotonic() + START_TIMEOUT_S
    ready, why = False, ""
    try:
        hello = sql_worker.recv_frame(worker.sock, _MAX_HEADER_BYTES, lambda: max(end - time.monotonic(), 0.001))
        ready = json.loads(hello) == {"kind": "ready"}
    except (EOFError, ValueError, OSError):  # TimeoutError is an OSError
        pass
    finally:
        if not ready:  # also on Ctrl-C while it starts
            why = f"no answer in {START_TIMEOUT_S:g} s" if worker.alive() else worker.ended()
            worker.kill()
    if not ready:
        return Reply("failed", f"the SQL worker did not start: {why}")
    _worker = worker
    return worker


def _exchange(worker: _Worker, request: dict[str, Any], table: pa.Table, deadline: float) -> tuple[Reply, bool]:
    """The reply, and whether the worker is fit for another query."""

    def left() -> float:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError
        return remaining

    data = sql_worker.ipc_bytes(table)
    if data.size > sql_worker.MAX_REQUEST_BYTES:
        return Reply("failed", f"the catalog is too large to query ({data.size >> 20} MiB as Arrow)"), True
    try:
        worker.sock.settimeout(left())
        sql_worker.send_frame(worker.sock, json.dumps(request).encode())
        sql_worker.send_frame(worker.sock, data)
        del data
        header = json.loads(sql_worker.recv_frame(worker.sock, _MAX_HEADER_BYTES, left))
        payload = sql_worker.recv_frame(worker.sock, sql_worker.MAX_RESULT_BYTES, left)
    except TimeoutError:
        return Reply("stopped"), False
    except (EOFError, OSError):  # after TimeoutError, an OSError too
        how = worker.ended()
        if how.endswith("SIGXCPU"):
            return Reply("stopped"), False  # its CPU time limit
        return Reply("failed", f"the SQL worker ended during the query ({how})"), False
    except sql_worker.FrameTooLarge:
        return Reply("too big"), False
    except ValueError:  # a header that is not JSON
        return Reply("failed", "the SQL worker's reply is malformed"), False
    if not isinstance(header, dict):
        return Reply("failed", "the SQL worker's reply is malformed"), False
    kind = str(header.get("kind"))
    if kind != "ok":  # after running out of memory, its heap stays large: replace it
        return Reply(kind, str(header.get("message", ""))), kind != "memory"
    try:
        result = pa.ipc.open_stream(pa.py_buffer(payload)).read_all()
        _validate(result)
    except pa.ArrowException as err:
        return Reply("failed", f"the SQL worker's result is malformed: {err}"), False
    return Reply("ok", columns=tuple(str(c) for c in header.get("columns", ())), table=result), True


def _out_of_range(kind: pa.DataType) -> bool:
    """Whether DuckDB may write values of `kind` (or its children) Arrow thinks out of range."""
    if pa.types.is_decimal(kind) or pa.types.is_time(kind):
        return True
    return any(_out_of_range(kind.field(i).type) for i in range(kind.num_fields))


def _validate(table: pa.Table) -> None:
    """Arrow's full validation of each column, or its structural one where DuckDB's values
    fail the full one (HUGEINT's extremes as `decimal128(38)`, `24:00:00` as `time64`)."""
    for column in table.columns:
        column.validate(full=not _out_of_range(column.type))


def ask(request: dict[str, Any], table: pa.Table, *, timeout_s: float) -> Reply:
    """Runs one request (see `sql_worker`) over `table` in the worker.

    Args:
        request: `{"op": "filter", "where": ...}` or `{"op": "query" | "rows", "sql": ...,
            "max_rows": ...}`; `timeout_s` is added.
        table: The catalog.
        timeout_s: Seconds the query may run; the worker is killed `GRACE_S` later.

    Returns:
        The reply; never raises for anything the query does.
    """
    with _lock:
        if _exiting.is_set():
            return Reply("failed", "the process is exiting")
        worker = _ready_worker()
        if isinstance(worker, Reply):
            return worker
        deadline = time.monotonic() + timeout_s + GRACE_S
        keep = False
        try:
            reply, keep = _exchange(worker, {**request, "timeout_s": timeout_s}, table, deadline)
        finally:
            if not keep:  # too slow, broken, out of memory, or interrupted here (Ctrl-C)
                _retire(worker)
        return Reply("failed", "the process is exiting") if _exiting.is_set() and not keep else reply


def _retire(worker: _Worker) -> None:
    global _worker
    worker.kill()
    if _worker is worker:
        _worker = None


def worker_pid() -> int | None:
    """The warm worker's process id (None if there is none)."""
    worker = _worker
    return worker.pid if worker is not None and worker.alive() else None


def shutdown() -> None:
    """Kills the warm worker, if any (it is also killed at exit); the next query starts one.

    Does not wait for a query in flight: its caller gets a `"failed"` reply.
    """
    worker = _worker
    if worker is None or worker.owner != os.getpid():
        return
    if _lock.acquire(blocking=False):
        try:
            _retire(worker)
        finally:
            _lock.release()
    else:
        worker.stop()  # the caller holding the lock sees its socket close, and retires it


def _at_exit() -> None:
    """Kills the worker; a query in flight on another thread fails, and none starts another."""
    _exiting.set()
    shutdown()


atexit.register(_at_exit)
