"""`rolldeck ls --where` and `rolldeck sql`: SQL (DuckDB) over the episode catalog.

`--where` is a DuckDB `WHERE` clause over the catalog's columns: `success and reward
< 50`, `task = 'pour' and not (reward >= 40)`, `"extra/score:cube_0" > 0.5` (names with
other characters than letters, digits and `_` in double quotes; strings in single quotes).
SQL's three-valued logic holds: a comparison with a missing value (the reward of an
incomplete episode) is unknown, and an unknown row is not selected. `rolldeck sql` takes
one whole `SELECT` (or `WITH ... SELECT`) over the table `episodes`.

Either runs on an in-memory database holding only the catalog (an Arrow table, not
copied), with external access (files, network, extensions) disabled, the configuration
locked and one statement allowed, so a query can read nothing but the catalog and write
nothing at all.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import duckdb
import pyarrow as pa

from analysis.errors import AnalysisError

TABLE = "episodes"
_ROW = "__rolldeck_row"


class FilterSyntaxError(AnalysisError):
    """A `--where` expression that does not parse, names an unknown column, or is refused."""


class QueryError(AnalysisError):
    """A `rolldeck sql` query that does not parse, fails, or is not one `SELECT`."""


def _connect(table: pa.Table) -> duckdb.DuckDBPyConnection:
    con = duckdb.connect(":memory:", config={"enable_external_access": False,
                                              "autoload_known_extensions": False,
                                              "autoinstall_known_extensions": False})  # fmt: skip
    con.register(TABLE, table)
    con.execute("SET lock_configuration = true")
    return con


def _first_line(err: duckdb.Error) -> str:
    return str(err).strip().splitlines()[0]


def filter_table(table: pa.Table, where: str) -> pa.Table:
    """The rows of `table` (in their order) for which the SQL condition `where` is true.

    Raises:
        FilterSyntaxError: Empty, not one condition, unknown column or function, or a
            query that tries to reach outside the catalog.
    """
    if not where.strip():
        raise FilterSyntaxError("--where: empty filter")
    indexed = table.append_column(_ROW, pa.array(range(table.num_rows), pa.int64()))
    con = _connect(indexed)
    sql = f"SELECT {_ROW} FROM {TABLE} WHERE ({where}) ORDER BY {_ROW}"
    try:
        if len(con.extract_statements(sql)) != 1:
            raise FilterSyntaxError(f"--where: one condition, not several statements: {where!r}")
        chosen = con.sql(sql).to_arrow_table().column(0)
    except duckdb.Error as err:
        raise FilterSyntaxError(f"--where {where!r}: {_first_line(err)}") from None
    finally:
        con.close()
    return table.take(chosen)


def select(rows: Sequence[dict[str, Any]], where: str) -> list[dict[str, Any]]:
    """`filter_table` on a list of rows: the rows (the same objects, in order) it keeps."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
    table = table.append_column("__rolldeck_pos", pa.array(range(len(rows)), pa.int64()))
    kept = filter_table(table, where).column("__rolldeck_pos").to_pylist()
    return [rows[i] for i in kept]


def query(table: pa.Table, sql: str) -> pa.Table:
    """Runs one read-only SQL statement over `table` (named `episodes`); returns its result.

    Raises:
        QueryError: Empty, several statements, not a `SELECT`/`WITH` query, a parse or
            binder error (unknown column, function), or an attempt to reach files or the
            network.
    """
    if not sql.strip():
        raise QueryError("empty query")
    con = _connect(table)
    try:
        statements = con.extract_statements(sql)
        if len(statements) != 1:
            raise QueryError(f"one statement, got {len(statements)}: {sql!r}")
        if statements[0].type != duckdb.StatementType.SELECT:
            kind = statements[0].type.name
            raise QueryError(f"only SELECT (or WITH ... SELECT) queries, not {kind}: {sql!r}")
        return con.sql(sql).to_arrow_table()
    except duckdb.Error as err:
        raise QueryError(_first_line(err)) from None
    finally:
        con.close()
