"""`rolldeck ls --where`: SQL (DuckDB) over the episode catalog, nothing home-made.

The expression is a DuckDB `WHERE` clause over the catalog's columns: `success and reward
< 50`, `task = 'pour' and not (reward >= 40)`, `"extra/score:cube_0" > 0.5` (names with
other characters than letters, digits and `_` in double quotes; strings in single quotes).
SQL's three-valued logic holds: a comparison with a missing value (the reward of an
incomplete episode) is unknown, and an unknown row is not selected.

The query runs on an in-memory database holding only the catalog, with external access
(files, network, extensions) disabled and one statement allowed, so a filter can read
nothing but the rows it filters.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import duckdb
import pyarrow as pa

from analysis.errors import AnalysisError

_ROW = "__rolldeck_row"


class FilterSyntaxError(AnalysisError):
    """A `--where` expression that does not parse, names an unknown column, or is refused."""


def select(rows: Sequence[dict[str, Any]], where: str) -> list[dict[str, Any]]:
    """The rows (in their order) for which the SQL condition `where` is true.

    Raises:
        FilterSyntaxError: Empty, not one condition, unknown column or function, or a
            query that tries to reach outside the catalog.
    """
    if not where.strip():
        raise FilterSyntaxError("--where: empty filter")
    keys = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{**{k: r.get(k) for k in keys}, _ROW: i} for i, r in enumerate(rows)])
    con = duckdb.connect(":memory:", config={"enable_external_access": False,
                                              "autoload_known_extensions": False,
                                              "autoinstall_known_extensions": False})  # fmt: skip
    try:
        con.register("episodes", table)
        con.execute("SET lock_configuration = true")
        sql = f"SELECT {_ROW} FROM episodes WHERE ({where}) ORDER BY {_ROW}"
        try:
            if len(con.extract_statements(sql)) != 1:
                raise FilterSyntaxError(f"--where: one condition, not several statements: {where!r}")
            chosen = [int(i) for (i,) in con.execute(sql).fetchall()]
        except duckdb.Error as err:
            first = str(err).splitlines()[0]
            raise FilterSyntaxError(f"--where {where!r}: {first}") from None
    finally:
        con.close()
    return [rows[i] for i in chosen]
