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

Either runs on an in-memory database holding only the catalog (an Arrow table, not
copied), with external access (files, network, extensions) disabled, the local file
system switched off (so not even DuckDB's temporary directory can be read, and nothing
spills to disk), `MEMORY_LIMIT` of DuckDB's managed memory (sorts, joins, aggregates,
results), `THREADS` threads, the configuration locked and one statement allowed, so a
query can read nothing but the catalog and write nothing at all. Each call is stopped
after `timeout_s` seconds (`DEFAULT_TIMEOUT_S`) by interrupting DuckDB from a timer
thread; DuckDB notices an interrupt between chunks of rows, so one costly expression
(`repeat('x', 2000000000)`) finishes its chunk first, and its temporary values are not
counted in `MEMORY_LIMIT`. Error messages are one line, with control characters escaped
(`analysis.terminal_text`).
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple, TypeVar

import duckdb
import pyarrow as pa
import pyarrow.compute as pc

from analysis.errors import AnalysisError
from analysis.terminal_text import terminal_text

TABLE = "episodes"
DEFAULT_TIMEOUT_S = 5.0
"""Seconds a filter or query may run before it is interrupted."""
MAX_ROWS = 100_000
"""`query`/`query_rows` refuse results with more rows than this."""
MEMORY_LIMIT = "256MB"
"""DuckDB's memory limit per query (nothing spills to disk, so a query needing more fails)."""
THREADS = 2
"""DuckDB worker threads per query."""
_ROW = "__rolldeck_row"
_T = TypeVar("_T")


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


def _connect(table: pa.Table) -> duckdb.DuckDBPyConnection:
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
    con.register(TABLE, table)
    con.execute("SET lock_configuration = true")
    return con


def _first_line(err: duckdb.Error) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _run(
    con: duckdb.DuckDBPyConnection,
    work: Callable[[], _T],
    timeout_s: float,
    error: type[AnalysisError],
    prefix: str,
) -> _T:
    """`work()` with DuckDB interrupted after `timeout_s`; a DuckDB error becomes `error`."""
    stopped = threading.Event()

    def stop() -> None:
        stopped.set()
        con.interrupt()

    timer = threading.Timer(timeout_s, stop)
    timer.daemon = True
    timer.start()
    try:
        return work()
    except duckdb.Error as err:
        if stopped.is_set():
            raise error(f"{prefix}query stopped after {timeout_s:g} s") from None
        raise error(terminal_text(prefix + _first_line(err))) from None
    finally:
        timer.cancel()


@contextlib.contextmanager
def _connection(table: pa.Table) -> Iterator[duckdb.DuckDBPyConnection]:
    con = _connect(table)
    try:
        yield con
    finally:
        con.close()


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


def _check_filter(con: duckdb.DuckDBPyConnection, sql: str, where: str) -> None:
    """Refuses `sql` unless it parses as `SELECT _ROW FROM TABLE WHERE <one row condition>`."""
    parsed = _parse(con, sql)
    if parsed.get("error"):
        kind = str(parsed.get("error_type", "parser")).capitalize()
        raise FilterSyntaxError(terminal_text(f"--where {where!r}: {kind} Error: {parsed.get('error_message')}"))
    statements = parsed["statements"]
    if len(statements) != 1:
        raise FilterSyntaxError(terminal_text(f"--where: one condition, not several statements: {where!r}"))
    (got,) = statements
    condition = got["node"].pop("where_clause", None)
    (want,) = _parse(con, f"SELECT {_ROW} FROM {TABLE} WHERE true")["statements"]
    want["node"].pop("where_clause")
    if condition is None or got != want:
        raise FilterSyntaxError(terminal_text(f"--where: not one condition over a row: {where!r}"))
    if _has_subquery(condition):
        raise FilterSyntaxError(terminal_text(f"--where: a subquery is not allowed (a filter sees one row): {where!r}"))


def _row_indices(chosen: pa.ChunkedArray, num_rows: int, where: str) -> pa.Array:
    """The selected row numbers, sorted; refused unless unique and within the table."""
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
    sql = f"SELECT {_ROW} FROM {TABLE} WHERE {where}"  # checked by the parser before it runs

    def work() -> pa.ChunkedArray:
        _check_filter(con, sql, where)
        return con.sql(sql).to_arrow_table().column(0)

    with _connection(indexed) as con:
        chosen = _run(con, work, timeout_s, FilterSyntaxError, f"--where {where!r}: ")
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


def _select_relation(con: duckdb.DuckDBPyConnection, sql: str) -> duckdb.DuckDBPyRelation:
    statements = con.extract_statements(sql)
    if len(statements) != 1:
        raise QueryError(terminal_text(f"one statement, got {len(statements)}: {sql!r}"))
    if statements[0].type != duckdb.StatementType.SELECT:
        kind = statements[0].type.name
        raise QueryError(terminal_text(f"only SELECT (or WITH ... SELECT) queries, not {kind}: {sql!r}"))
    return con.sql(sql)


def _bounded(count: int, max_rows: int) -> None:
    if count > max_rows:
        raise QueryError(f"result refused: more than {max_rows} rows (add a LIMIT, a WHERE or a GROUP BY)")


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
    if not sql.strip():
        raise QueryError("empty query")

    def work() -> pa.Table:
        return _select_relation(con, sql).limit(max_rows + 1).to_arrow_table()

    with _connection(table) as con:
        result = _run(con, work, timeout_s, QueryError, "")
    _bounded(result.num_rows, max_rows)
    return result


def query_rows(
    table: pa.Table, sql: str, *, timeout_s: float = DEFAULT_TIMEOUT_S, max_rows: int = MAX_ROWS
) -> QueryResult:
    """`query`, as Python values (see `QueryResult`) for printing.

    Raises:
        QueryError: As `query`.
    """
    if not sql.strip():
        raise QueryError("empty query")

    def work() -> QueryResult:
        relation = _select_relation(con, sql)
        return QueryResult(tuple(relation.columns), relation.limit(max_rows + 1).fetchall())

    with _connection(table) as con:
        result = _run(con, work, timeout_s, QueryError, "")
    _bounded(len(result.rows), max_rows)
    return result
