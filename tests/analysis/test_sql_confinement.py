"""`rolldeck ls --where` and `rolldeck sql` confined: no files, bounded time, rows and memory."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pyarrow as pa
import pytest
from perception_helpers import RECORDINGS
from rolldeck_test_helpers import run_cli

from analysis import where
from analysis.where import FilterSyntaxError, QueryError, filter_table, query, query_rows
from pipelines.cli import main

SECRET = "TOPSECRET-4f1d"
RUN = RECORDINGS / "pour"
TABLE = pa.table({"reward": [1.0, 2.0, 3.0], "task": ["pour", "push", "pour"]})


def _plant(kind: str, cwd: Path) -> str:
    """Puts something readable at `.tmp/<name>` (or `:memory:`) in `cwd`; returns its path."""
    if kind == "temp dir":  # DuckDB's default temp_directory, allowed despite external access off
        (cwd / ".tmp").mkdir()
        (cwd / ".tmp" / "secret.txt").write_text(f"{SECRET}\n")
        return ".tmp/secret.txt"
    if kind == "temp dir -> /etc":
        (cwd / ".tmp").symlink_to("/etc")
        return ".tmp/passwd"
    (cwd / ":memory:").write_text(f"{SECRET}\n")  # the in-memory database's own allowed path
    return ":memory:"


READS = [
    "SELECT * FROM read_text('{f}')",
    "SELECT * FROM glob('.tmp/*')",
    "SELECT * FROM glob('{f}')",
    "SELECT * FROM read_csv('{f}', header = false)",
    "SELECT * FROM read_blob('{f}')",
]


@pytest.mark.parametrize("kind", ["temp dir", "temp dir -> /etc", ":memory: file"])
@pytest.mark.parametrize("sql", READS)
def test_sql_reads_no_file_not_even_the_temp_directory(
    kind: str, sql: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    sql = sql.format(f=_plant(kind, tmp_path))
    assert main(["sql", sql, str(RUN), "--no-cache"]) == 1
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and "disabled by configuration" in err, err
    assert SECRET not in err and "root:" not in err


@pytest.mark.parametrize("kind", ["temp dir", "temp dir -> /etc", ":memory: file"])
@pytest.mark.parametrize(
    "condition",
    [
        "(SELECT count(*) FROM read_text('{f}')) > 0",
        "task IN (SELECT content FROM read_text('{f}'))",
        "exists (SELECT * FROM glob('.tmp/*'))",
        "(SELECT count(*) FROM read_csv('{f}', header = false)) > 0",
    ],
)
def test_where_reads_no_file(
    kind: str, condition: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    condition = condition.format(f=_plant(kind, tmp_path))
    assert main(["ls", str(RUN), "--no-cache", "--where", condition]) == 1
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and SECRET not in err and "root:" not in err, err


def test_the_connection_itself_reads_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Below the `--where` parse check: the DuckDB connection reaches no file at all."""
    monkeypatch.chdir(tmp_path)
    _plant("temp dir", tmp_path)
    con = where._connect(TABLE)
    try:
        for sql in ("SELECT * FROM read_text('.tmp/secret.txt')", "SELECT * FROM glob('.tmp/*')"):
            with pytest.raises(where.duckdb.PermissionException):
                con.sql(sql).fetchall()
        with pytest.raises(where.duckdb.Error, match="configuration"):
            con.execute("SET temp_directory = '.tmp'")
    finally:
        con.close()


def test_a_query_too_big_for_memory_fails_without_spilling(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(QueryError, match="Out of Memory") as err:
        query(TABLE, "SELECT count(*) FROM (SELECT range FROM range(40000000) ORDER BY random())")
    assert len(str(err.value).splitlines()) == 1
    assert list(tmp_path.iterdir()) == [], "nothing spilled into the working directory"


@pytest.mark.parametrize(
    "sql",
    [
        "SELECT * FROM episodes WHERE reward > (SELECT count(*) FROM range(10000000000000))",
        "WITH RECURSIVE t(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM t) SELECT count(*) FROM t",
    ],
)
def test_a_query_stops_at_its_time_limit(sql: str) -> None:
    start = time.monotonic()
    with pytest.raises(QueryError, match=r"^query stopped after 0\.5 s$"):
        query(TABLE, sql, timeout_s=0.5)
    with pytest.raises(QueryError, match=r"^query stopped after 0\.5 s$"):
        query_rows(TABLE, sql, timeout_s=0.5)
    assert time.monotonic() - start < 2 * (0.5 + 1.0), "each ends within the limit (and a second)"


def test_a_filter_stops_at_its_time_limit() -> None:
    table = pa.table({"x": pa.array(range(3_000_000), pa.int64())})
    start = time.monotonic()
    with pytest.raises(FilterSyntaxError, match=r"query stopped after 0\.5 s$"):
        filter_table(table, "length(repeat(md5(x::varchar), 100)) < 0", timeout_s=0.5)
    assert time.monotonic() - start < 0.5 + 1.5
    start = time.monotonic()  # a subquery is refused before it runs at all
    with pytest.raises(FilterSyntaxError, match="subquery"):
        filter_table(TABLE, "reward > (SELECT count(*) FROM range(10000000000000))")
    assert time.monotonic() - start < 1.0
    assert filter_table(table, "x < 3", timeout_s=5.0).num_rows == 3, "a fresh connection: no stale interrupt"


def test_results_are_bounded_in_rows() -> None:
    with pytest.raises(QueryError, match=f"^result refused: more than {where.MAX_ROWS} rows"):
        query(TABLE, "SELECT range FROM range(150000000)")
    with pytest.raises(QueryError, match="^result refused: more than 2 rows"):
        query_rows(TABLE, "SELECT * FROM episodes", max_rows=2)
    assert query(TABLE, "SELECT * FROM episodes ORDER BY reward DESC", max_rows=3).column("reward").to_pylist() == [3.0, 2.0, 1.0]
    got = query_rows(TABLE, "SELECT task, 1 AS n, 2 AS n FROM episodes ORDER BY reward LIMIT 2")
    assert got.columns == ("task", "n", "n") and got.rows == [("pour", 1, 2), ("push", 1, 2)]


def test_values_python_cannot_hold_become_text() -> None:
    got = query_rows(TABLE, "SELECT date, timestamp, date_array FROM test_all_types()")
    assert got.rows[0][0] == "5877642-06-25 (BC)" and isinstance(got.rows[1][1], str)


def _assert_clean(result: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in result.stderr + result.stdout, result.stderr[-2000:]
    assert "internal error" not in result.stderr


@pytest.mark.parametrize("fmt", [[], ["--json"], ["--csv"]])
def test_cli_prints_every_duckdb_type(fmt: list[str]) -> None:
    result = run_cli("sql", "SELECT * FROM test_all_types()", RUN, "--no-cache", *fmt)
    _assert_clean(result)
    assert result.returncode == 0 and "5877642-06-25 (BC)" in result.stdout


def test_cli_refuses_a_huge_result_in_one_line() -> None:
    start = time.monotonic()
    result = run_cli("sql", "SELECT range FROM range(150000000)", RUN, "--no-cache")
    _assert_clean(result)
    assert result.returncode == 1 and result.stdout == ""
    assert result.stderr.splitlines() == [f"rolldeck sql: error: result refused: more than {where.MAX_ROWS} rows (add a LIMIT, a WHERE or a GROUP BY)"]
    assert time.monotonic() - start < 30


def test_cli_stops_a_long_query_in_one_line() -> None:
    sql = "WITH RECURSIVE t(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM t) SELECT count(*) FROM t"
    start = time.monotonic()
    result = run_cli("sql", sql, RUN, "--no-cache")
    took = time.monotonic() - start
    _assert_clean(result)
    assert result.returncode == 1
    assert result.stderr.splitlines() == [f"rolldeck sql: error: query stopped after {where.DEFAULT_TIMEOUT_S:g} s"]
    assert took < where.DEFAULT_TIMEOUT_S + 10, took


def test_no_file_is_left_in_the_working_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    query(TABLE, "SELECT task, count(*) FROM episodes GROUP BY ALL")
    filter_table(TABLE, "reward > 1")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("condition", ["list_sum(range(100000000)) > 0", "length(repeat('x', 2000000000)) > 0"])
def test_ls_refuses_an_expression_too_big_for_memory_in_one_line(condition: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Temporaries inside one expression, which DuckDB's `memory_limit` does not count."""
    start = time.monotonic()
    assert main(["ls", str(RUN), "--no-cache", "--where", condition]) == 1
    assert time.monotonic() - start < where.DEFAULT_TIMEOUT_S
    out, err = capsys.readouterr()
    assert out == "" and err.splitlines() == [f"rolldeck ls: error: --where {condition!r}: query refused: it needed more than 1 GiB of memory"], err
