"""The SQL worker: the child process that runs `analysis.where`'s confined DuckDB queries.

`analysis.sql_process` starts it as a script (`python -P sql_worker.py FD PARENT_PID`, a
fresh interpreter: no fork of a parent that has threads) and keeps it warm. It imports only
the standard library, DuckDB and pyarrow (not the `analysis` package), dies with its parent
(`PR_SET_PDEATHSIG`, and EOF on its socket), ignores Ctrl-C (its parent decides), works in
`/`, and caps itself: its address space at what it maps once warm plus `QUERY_MEMORY`
(`RLIMIT_AS`, so DuckDB's temporaries inside an expression fail to allocate instead of
taking the machine) and, per query, its CPU time (`RLIMIT_CPU`). Inside it every query still
gets the in-process confinement (`connect`: no file system, `MEMORY_LIMIT`, `THREADS`,
locked configuration, an interrupt at the time limit). A query is one request over the
socket: a JSON header and the catalog as Arrow IPC; the reply is a JSON header and the
result as Arrow IPC, at most `MAX_RESULT_BYTES` (each a `send_frame` frame).
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import resource
import signal
import socket
import struct
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import duckdb
import pyarrow as pa

TABLE = "episodes"
ROW = "__rolldeck_row"
"""The row-number column a filter selects."""
MEMORY_LIMIT = "256MB"
"""DuckDB's memory limit per query (nothing spills to disk, so a query needing more fails)."""
THREADS = 2
"""DuckDB worker threads per query."""
QUERY_MEMORY = 1 << 30
"""Bytes of address space a query may add to the warm worker's own (`RLIMIT_AS`)."""
QUERY_MEMORY_TEXT = "1 GiB"
MAX_RESULT_BYTES = 64 << 20
"""A result larger than this as Arrow IPC is refused."""
MAX_REQUEST_BYTES = 512 << 20
"""Largest request frame (the catalog as Arrow IPC) either side accepts."""
_LENGTH = struct.Struct("!Q")
_PR_SET_PDEATHSIG = 1
_T = TypeVar("_T")


class WorkerError(Exception):
    """A query the worker answers with an error.

    Attributes:
        kind: `"error"` (the message says why), `"stopped"` (its time limit),
            `"memory"` (it needed more than `QUERY_MEMORY`) or `"rows"` (too many rows).
    """

    def __init__(self, kind: str, message: str = "") -> None:
        super().__init__(message)
        self.kind = kind


def connect(table: pa.Table, *, lossless: bool = False) -> duckdb.DuckDBPyConnection:
    """An in-memory DuckDB holding only `table` (as `episodes`), reaching no file.

    Args:
        table: The catalog; registered, not copied.
        lossless: Arrow results keep every DuckDB type (`arrow_lossless_conversion`).
    """
    config: dict[str, Any] = {
        "enable_external_access": False,
        "autoload_known_extensions": False,
        "autoinstall_known_extensions": False,
        "allow_community_extensions": False,
        "allow_persistent_secrets": False,
        "temp_directory": "",  # the default, ".tmp", is readable even without external access
        "max_temp_directory_size": "0B",
        "memory_limit": MEMORY_LIMIT,
        "threads": THREADS,
    }
    con = duckdb.connect(":memory:", config=config)
    # Also shuts files that external access still allows (the temporary directory, the
    # `:memory:` database's own WAL paths): the catalog is an Arrow table, needing none.
    con.execute("SET disabled_filesystems = 'LocalFileSystem'")
    con.execute("SET enable_progress_bar = false")
    if lossless:
        con.execute("SET arrow_lossless_conversion = true")
    con.register(TABLE, table)
    con.execute("SET lock_configuration = true")
    return con


def _first_line(err: duckdb.Error) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _out_of_address_space(err: duckdb.OutOfMemoryException) -> bool:
    """A failed allocation (`RLIMIT_AS`), not DuckDB's own `MEMORY_LIMIT`."""
    text = str(err)
    return "bad allocation" in text or "Allocation failure" in text


def _interrupted(con: duckdb.DuckDBPyConnection, work: Callable[[], _T], timeout_s: float, prefix: str) -> _T:
    """`work()` with DuckDB interrupted after `timeout_s`; a DuckDB error becomes `WorkerError`."""
    stopped = threading.Event()

    def stop() -> None:
        stopped.set()
        con.interrupt()

    timer = threading.Timer(timeout_s, stop)
    timer.daemon = True
    timer.start()
    try:
        return work()
    except duckdb.OutOfMemoryException as err:
        if _out_of_address_space(err):
            raise WorkerError("memory") from None
        raise WorkerError("error", prefix + _first_line(err)) from None
    except duckdb.Error as err:
        if stopped.is_set():
            raise WorkerError("stopped") from None
        raise WorkerError("error", prefix + _first_line(err)) from None
    finally:
        timer.cancel()


def _parse(con: duckdb.DuckDBPyConnection, sql: str) -> dict[str, Any]:
    """DuckDB's parse of `sql` as JSON (`json_serialize_sql`), query locations removed."""
    (text,) = con.execute("SELECT json_serialize_sql(?::VARCHAR)", [sql]).fetchall()[0]
    return _without_locations(json.loads(text))


def _without_locations(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _without_locations(v) for k, v in node.items() if not k.startswith("query_location")}
    if isinstance(node, list):
        return [_without_locations(v) for v in node]
    return node


def _has_subquery(node: Any) -> bool:
    if isinstance(node, dict):
        if node.get("class") == "SUBQUERY" or {"subquery", "select_list", "from_table"} & node.keys():
            return True
        return any(_has_subquery(v) for v in node.values())
    if isinstance(node, list):
        return any(_has_subquery(v) for v in node)
    return False


def check_filter(con: duckdb.DuckDBPyConnection, sql: str, where: str) -> None:
    """Refuses `sql` unless it parses as `SELECT ROW FROM TABLE WHERE <one row condition>`.

    Raises:
        WorkerError: Kind `"error"`, saying why.
    """
    parsed = _parse(con, sql)
    if parsed.get("error"):
        kind = str(parsed.get("error_type", "parser")).capitalize()
        raise WorkerError("error", f"--where {where!r}: {kind} Error: {parsed.get('error_message')}")
    statements = parsed["statements"]
    if len(statements) != 1:
        raise WorkerError("error", f"--where: one condition, not several statements: {where!r}")
    (got,) = statements
    condition = got["node"].pop("where_clause", None)
    (want,) = _parse(con, f"SELECT {ROW} FROM {TABLE} WHERE true")["statements"]
    want["node"].pop("where_clause")
    if condition is None or got != want:
        raise WorkerError("error", f"--where: not one condition over a row: {where!r}")
    if _has_subquery(condition):
        raise WorkerError("error", f"--where: a subquery is not allowed (a filter sees one row): {where!r}")


def filter_rows(table: pa.Table, where: str, timeout_s: float) -> pa.Table:
    """The `ROW` values (one column) of `table`'s rows for which `where` is true."""
    sql = f"SELECT {ROW} FROM {TABLE} WHERE {where}"  # checked by the parser before it runs
    con = connect(table)
    try:

        def work() -> pa.Table:
            check_filter(con, sql, where)
            return con.sql(sql).to_arrow_table()

        return _interrupted(con, work, timeout_s, f"--where {where!r}: ")
    finally:
        con.close()


def select_rows(
    table: pa.Table, sql: str, timeout_s: float, max_rows: int, *, lossless: bool
) -> tuple[list[str], pa.Table]:
    """The column names and result (at most `max_rows` rows) of one `SELECT` over `table`.

    Raises:
        WorkerError: Not one `SELECT`, a DuckDB error, stopped, out of memory, or (kind
            `"rows"`) more than `max_rows` rows.
    """
    con = connect(table, lossless=lossless)
    try:

        def work() -> tuple[list[str], pa.Table]:
            statements = con.extract_statements(sql)
            if len(statements) != 1:
                raise WorkerError("error", f"one statement, got {len(statements)}: {sql!r}")
            if statements[0].type != duckdb.StatementType.SELECT:
                kind = statements[0].type.name
                raise WorkerError("error", f"only SELECT (or WITH ... SELECT) queries, not {kind}: {sql!r}")
            relation = con.sql(sql)
            return list(relation.columns), relation.limit(max_rows + 1).to_arrow_table()

        columns, result = _interrupted(con, work, timeout_s, "")
    finally:
        con.close()
    if result.num_rows > max_rows:
        raise WorkerError("rows")
    return columns, result


class FrameTooLarge(ValueError):
    """A frame longer than its reader accepts."""


def send_frame(sock: socket.socket, payload: bytes | pa.Buffer) -> None:
    """Sends `payload` with its length in front (8 bytes, big-endian)."""
    view = memoryview(payload)
    sock.sendall(_LENGTH.pack(view.nbytes))
    sock.sendall(view)


def recv_frame(sock: socket.socket, limit: int, deadline: Callable[[], float | None] = lambda: None) -> bytearray:
    """Receives one `send_frame` frame.

    Args:
        sock: The socket.
        limit: Largest payload accepted.
        deadline: Seconds left, set as the socket's timeout before each read (None: none).

    Raises:
        EOFError: The other end closed the socket.
        FrameTooLarge: The frame is larger than `limit`.
        TimeoutError: The deadline passed.
    """
    (size,) = _LENGTH.unpack(_recv_exactly(sock, _LENGTH.size, deadline))
    if size > limit:
        raise FrameTooLarge(f"frame of {size} bytes, more than {limit}")
    return _recv_exactly(sock, size, deadline)


def _recv_exactly(sock: socket.socket, size: int, deadline: Callable[[], float | None]) -> bytearray:
    data = bytearray(size)
    view, got = memoryview(data), 0
    while got < size:
        sock.settimeout(deadline())
        n = sock.recv_into(view[got:])
        if not n:
            raise EOFError("the other end closed the socket")
        got += n
    return data


def ipc_bytes(table: pa.Table) -> pa.Buffer:
    """`table` as one Arrow IPC stream."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return sink.getvalue()


def _answer(request: dict[str, Any], data: bytearray) -> tuple[dict[str, Any], pa.Buffer | bytes]:
    """The reply header and payload for one request."""
    timeout_s = float(request["timeout_s"])
    table = pa.ipc.open_stream(pa.py_buffer(data)).read_all()
    _limit_cpu(timeout_s)
    columns: list[str] = []
    try:
        if request["op"] == "filter":
            result = filter_rows(table, str(request["where"]), timeout_s)
        else:
            lossless = request["op"] == "rows"
            sql, max_rows = str(request["sql"]), int(request["max_rows"])
            columns, result = select_rows(table, sql, timeout_s, max_rows, lossless=lossless)
            if lossless:  # positional names: DuckDB reads the rows back, duplicates and all
                result = result.rename_columns([f"c{i}" for i in range(result.num_columns)])
        del table
        payload = ipc_bytes(result)
    except WorkerError as err:
        return {"kind": err.kind, "message": str(err)}, b""
    except MemoryError:
        return {"kind": "memory", "message": ""}, b""
    if payload.size > MAX_RESULT_BYTES:
        return {"kind": "too big", "message": ""}, b""
    return {"kind": "ok", "message": "", "columns": columns}, payload


def _limit_cpu(timeout_s: float) -> None:
    """`RLIMIT_CPU` (soft) a little past what `THREADS` threads use in `timeout_s` from now."""
    used = resource.getrusage(resource.RUSAGE_SELF)
    budget = math.ceil(used.ru_utime + used.ru_stime + timeout_s * (THREADS + 1)) + 2
    _, hard = resource.getrlimit(resource.RLIMIT_CPU)
    resource.setrlimit(resource.RLIMIT_CPU, (budget if hard == resource.RLIM_INFINITY else min(budget, hard), hard))


def _address_space() -> int:
    """Bytes of address space mapped now (Linux `/proc/self/statm`; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * resource.getpagesize()
    except OSError:
        return 0


def _limit_memory() -> None:
    """Caps the address space at what is mapped now plus `QUERY_MEMORY`; no core dumps."""
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    limit = _address_space() + QUERY_MEMORY
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # it died before the line above
        os._exit(0)


def main(argv: list[str]) -> int:
    """Serves requests on the socket `argv[1]` (a file descriptor) until it closes."""
    fd, parent = int(argv[1]), int(argv[2])
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.chdir("/")
    sock = socket.socket(fileno=fd)
    filter_rows(pa.table({ROW: pa.array([0], pa.int64())}), f"{ROW} = 0", 5.0)  # warm
    _limit_memory()
    send_frame(sock, b'{"kind": "ready"}')
    while True:
        try:
            request = json.loads(recv_frame(sock, MAX_REQUEST_BYTES))
            data = recv_frame(sock, MAX_REQUEST_BYTES)
        except EOFError:
            return 0
        header, payload = _answer(request, data)
        del data
        send_frame(sock, json.dumps(header).encode())
        send_frame(sock, payload)


if __name__ == "__main__":
    sys.exit(main(sys.argv))
