"""`rolldeck ls --where` and `rolldeck sql`: SQL (DuckDB) over the episode catalog.

`--where` is a DuckDB `WHERE` condition over one catalog row: `success and reward < 50`,
`task = 'pour' and not (reward >= 40)`, `"extra/score:cube_0" > 0.5` (names with other
characters than letters, digits and `_` in double quotes; strings in single quotes).
SQL's three-valued logic holds: a comparison with a missing value (the reward of an
incomplete episode) is unknown, and an unknown row is not selected. The condition must be
exactly one expression: DuckDB's parser checks that `SELECT row FROM episodes WHERE <it>`
is that query and nothing more (no set operation, `LIMIT`, `GROUP BY`, second statement),
and a subquery anywhere in it is refused (a filter looks at one row, not at tables).
`rolldeck sql` takes one whole `SELECT` (or `WITH ... SELECT`) over the table `episodes`;
a result of more than `MAX_ROWS` rows is refused (not truncated), so that what is printed
is always the whole answer.

Either runs in a separate process (`analysis.sql_process`, `analysis.sql_worker`), one
kept warm and reused, on an in-memory database holding only the catalog (sent as Arrow),
with external access (files, network, extensions) disabled, the local file system switched
off (so not even DuckDB's temporary directory can be read, and nothing spills to disk),
`MEMORY_LIMIT` of DuckDB's managed memory (sorts, joins, aggregates, results), `THREADS`
threads, the configuration locked and one statement allowed, so a query can read nothing
but the catalog and write nothing at all. The process itself may grow by at most
`sql_worker.QUERY_MEMORY` (1 GiB, `RLIMIT_AS`: this also bounds the temporaries inside one
expression, which `MEMORY_LIMIT` does not count, so `list_sum(range(100000000))` is refused
at once) and is killed if it has not answered `sql_process.GRACE_S` after `timeout_s`
(`DEFAULT_TIMEOUT_S`) seconds: DuckDB, interrupted at `timeout_s`, notices only between
chunks of rows, so one costly expression would otherwise finish its chunk first. Results
are at most `sql_worker.MAX_RESULT_BYTES` as Arrow. Starting the process costs some 0.3 s
(the first query of a process, and the next after one was killed or ran out of memory);
a warm one adds about 2 ms to a query. Error messages are one line, with
control characters escaped (`analysis.terminal_text`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import duckdb
import pyarrow as pa
import pyarrow.compute as pc

from analysis import sql_process, sql_worker
from analysis.errors import AnalysisError
from analysis.sql_worker import MAX_RESULT_BYTES, QUERY_MEMORY_TEXT, ROW
from analysis.sql_worker import MEMORY_LIMIT as MEMORY_LIMIT
from analysis.sql_worker import TABLE as TABLE
from analysis.sql_worker import THREADS as THREADS
from analysis.terminal_text import terminal_text

DEFAULT_TIMEOUT_S = 5.0
"""Seconds a filter or query may run before it is stopped."""
MAX_ROWS = 100_000
"""`query`/`query_rows` refuse results with more rows than this."""
_ROW = ROW
_connect = sql_worker.connect
"""The confined connection a query runs on (in the worker)."""


class FilterSyntaxError(AnalysisError):
    """A `--where` expression that does not parse, names an unknown column, or is refused."""


class QueryError(AnalysisError):
    """A `rolldeck sql` query that does not parse, fails, runs too long, or is not one `SELECT`."""


class QueryResult(NamedTuple):
    """The result of `query_rows`.

    Attributes:
        columns: Column names, in order (duplicates kept).
        rows: One tuple per row; values Python cannot hold (dates beyond year 9999, say)
            come as DuckDB's text for them.
    """

    columns: tuple[str, ...]
    rows: list[tuple[Any, ...]]


def _result(reply: sql_process.Reply, error: type[AnalysisError], prefix: str, *, timeout_s: float,
            max_rows: int = MAX_ROWS) -> pa.Table:  # fmt: skip
    """The reply's table, or `error` saying (in one escaped line) why there is none."""
    if reply.kind == "ok" and reply.table is not None:
        return reply.table
    if reply.kind == "error":
        message = reply.message
    elif reply.kind == "stopped":
        message = f"{prefix}query stopped after {timeout_s:g} s"
    elif reply.kind == "memory":
        message = f"{prefix}query refused: it needed more than {QUERY_MEMORY_TEXT} of memory"
    elif reply.kind == "rows":
        message = _too_many_rows(max_rows)
    elif reply.kind == "too big":
        message = f"{prefix}result refused: more than {MAX_RESULT_BYTES >> 20} MiB"
    else:
        message = f"{prefix}query failed: {reply.message or reply.kind}"
    raise error(terminal_text(message)) from None


def _row_indices(chosen: pa.ChunkedArray, num_rows: int, where: str) -> pa.Array:
    """The selected row numbers, sorted; refused unless unique and within the table."""
    if not pa.types.is_integer(chosen.type):
        raise FilterSyntaxError(terminal_text(f"--where: refused, it selects rows not in the catalog: {where!r}"))
    rows = chosen.combine_chunks().cast(pa.int64())
    valid = not rows.null_count and (
        not len(rows)
        or (pc.min(rows).as_py() >= 0 and pc.max(rows).as_py() < num_rows and len(pc.unique(rows)) == len(rows))
    )
    if not valid:
        raise FilterSyntaxError(terminal_text(f"--where: refused, it selects rows not in the catalog: {where!r}"))
    return pc.take(rows, pc.sort_indices(rows))


def filter_table(table: pa.Table, where: str, *, timeout_s: float = DEFAULT_TIMEOUT_S) -> pa.Table:
    """The rows of `table` (in their order) for which the SQL condition `where` is true.

    Args:
        table: The catalog (any Arrow table).
        where: One SQL condition over a row (see the module docstring).
        timeout_s: Seconds before the filter is stopped.

    Raises:
        FilterSyntaxError: Empty, not exactly one condition, a subquery, unknown column or
            function, a query that tries to reach outside the catalog, or one that ran
            longer than `timeout_s`.
    """
    if not where.strip():
        raise FilterSyntaxError("--where: empty filter")
    base = table.drop_columns([_ROW]) if _ROW in table.column_names else table
    indexed = base.append_column(_ROW, pa.array(range(table.num_rows), pa.int64()))
    reply = sql_process.ask({"op": "filter", "where": where}, indexed, timeout_s=timeout_s)
    result = _result(reply, FilterSyntaxError, f"--where {where!r}: ", timeout_s=timeout_s)
    chosen = result.column(0) if result.num_columns == 1 else pa.chunked_array([], pa.string())
    return table.take(_row_indices(chosen, table.num_rows, where))


def select(
    rows: Sequence[dict[str, Any]], where: str, *, timeout_s: float = DEFAULT_TIMEOUT_S
) -> list[dict[str, Any]]:
    """`filter_table` on a list of rows: the rows (the same objects, in order) it keeps."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
    table = table.append_column("__rolldeck_pos", pa.array(range(len(rows)), pa.int64()))
    kept = filter_table(table, where, timeout_s=timeout_s).column("__rolldeck_pos").to_pylist()
    return [rows[i] for i in kept]


def _too_many_rows(max_rows: int) -> str:
    return f"result refused: more than {max_rows} rows (add a LIMIT, a WHERE or a GROUP BY)"


def _run_query(
    op: str, table: pa.Table, sql: str, timeout_s: float, max_rows: int
) -> tuple[tuple[str, ...], pa.Table]:
    """The result's column names (`"rows"` only) and table, from the worker."""
    if not sql.strip():
        raise QueryError("empty query")
    reply = sql_process.ask({"op": op, "sql": sql, "max_rows": max_rows}, table, timeout_s=timeout_s)
    result = _result(reply, QueryError, "", timeout_s=timeout_s, max_rows=max_rows)
    if result.num_rows > max_rows:
        raise QueryError(_too_many_rows(max_rows))
    if op == "rows" and len(reply.columns) != result.num_columns:
        raise QueryError("query failed: the SQL worker's reply is malformed")
    return reply.columns, result


def query(
    table: pa.Table, sql: str, *, timeout_s: float = DEFAULT_TIMEOUT_S, max_rows: int = MAX_ROWS
) -> pa.Table:
    """Runs one read-only SQL statement over `table` (named `episodes`); returns its result.

    Args:
        table: The catalog.
        sql: One `SELECT` (or `WITH ... SELECT`).
        timeout_s: Seconds before the query is stopped.
        max_rows: Largest result returned; a larger one is refused.

    Raises:
        QueryError: Empty, several statements, not a `SELECT`/`WITH` query, a parse or
            binder error (unknown column, function), an attempt to reach files or the
            network, too much memory or time, or more than `max_rows` rows.
    """
    return _run_query("query", table, sql, timeout_s, max_rows)[1]


def query_rows(
    table: pa.Table, sql: str, *, timeout_s: float = DEFAULT_TIMEOUT_S, max_rows: int = MAX_ROWS
) -> QueryResult:
    """`query`, as Python values (see `QueryResult`) for printing.

    Raises:
        QueryError: As `query`.
    """
    columns, result = _run_query("rows", table, sql, timeout_s, max_rows)
    # DuckDB turns the (lossless) Arrow result into Python values, as its `fetchall` does.
    con = duckdb.connect(":memory:", config={"enable_external_access": False, "threads": 1})
    try:
        rows = con.from_arrow(result).fetchall()
    finally:
        con.close()
    return QueryResult(columns, rows)
