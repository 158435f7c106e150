"""The episode catalog (from MCAP summaries) and `rolldeck ls --where`."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pyarrow as pa
import pytest
from perception_helpers import RECORDINGS, copy_plain_run

from analysis import catalog as catalog_mod
from analysis import where as where_mod
from analysis.batch import find_runs
from analysis.catalog import build_catalog, cache_path
from analysis.where import FilterSyntaxError, QueryError, query, select
from pipelines.cli import main

ROWS = [
    {"file": "a", "success": True, "reward": 40.0, "task": "pour"},
    {"file": "b", "success": True, "reward": 90.0, "task": "push"},
    {"file": "c", "success": False, "reward": 10.0, "task": "pour"},
    {"file": "d", "success": None, "reward": None, "task": "pour"},  # incomplete
]


@pytest.mark.parametrize(
    ("expr", "files"),
    [
        ("success and reward < 50", ["a"]),
        ("not success", ["c"]),
        ("success or reward < 20", ["a", "b", "c"]),
        ("task == 'pour' and not (reward >= 40)", ["c"]),
        ("task = 'push'", ["b"]),
        ("reward between 30 and 95 and task like 'p%'", ["a", "b"]),
        ("reward > 1e1", ["a", "b"]),
        ("success = null", []),  # comparisons with null are unknown
    ],
)
def test_where_selects(expr: str, files: list[str]) -> None:
    assert [r["file"] for r in select(ROWS, expr)] == files


@pytest.mark.parametrize(
    "expr",
    [
        "__import__('os')",
        "reward <",
        "rewards > 1",
        "success and",
        "true) union select 1 from read_csv('/etc/passwd'",
        "true; drop table episodes",
        "(success",
        "1; 2",
        "",
        # Injected around the built `SELECT ... WHERE <expr>`: not one condition over a row.
        "true) UNION ALL SELECT 0 FROM range(3) --",
        "true) UNION ALL SELECT 5 --",
        "true UNION ALL SELECT 0 FROM range(3)",
        "true UNION ALL SELECT 5",
        "false UNION SELECT 2",
        "true LIMIT 1",
        "true ORDER BY 1 DESC",
        "true GROUP BY ALL",
        "true QUALIFY true",
        "true; SELECT 5",
        # Comments do not hide what follows them.
        "true) LIMIT 1 --",
        "true) ORDER BY 1 DESC --",
        "true --\nUNION ALL SELECT 5",
        "true /* */ UNION /* */ ALL SELECT 5",
        "true) /*",
        "true /*",
        # A filter looks at one row: no subqueries.
        "reward > (SELECT 1)",
        "reward > (SELECT count(*) FROM range(10000000000000))",
        "exists (SELECT 1)",
        "task IN (SELECT 'pour')",
        "reward = ANY (SELECT 40.0)",
        "[x FOR x IN (SELECT 1)] IS NOT NULL",
    ],
)
def test_where_rejects_bad_or_unsafe_input(expr: str) -> None:
    with pytest.raises(FilterSyntaxError) as err:
        select(ROWS, expr)
    assert len(str(err.value).splitlines()) <= 1


def test_where_comment_at_the_end_is_harmless() -> None:
    assert [r["file"] for r in select(ROWS, "success -- ) OR true")] == ["a", "b"]
    assert [r["file"] for r in select(ROWS, "/* reward < 50 */ not success")] == ["c"]


def test_where_row_indices_are_checked_before_take() -> None:
    chosen = pa.chunked_array([pa.array([2, 0], pa.int64())])
    assert where_mod._row_indices(chosen, 3, "x").to_pylist() == [0, 2]
    for bad in ([5], [-1], [1, 1], [None]):
        with pytest.raises(FilterSyntaxError, match="rows not in the catalog"):
            where_mod._row_indices(pa.chunked_array([pa.array(bad, pa.int64())]), 3, "x")


@pytest.mark.parametrize(
    "expr", ["true) UNION ALL SELECT 0 FROM range(3) --", "true) UNION ALL SELECT 5 --", "true UNION ALL SELECT 5"]
)
def test_ls_where_injection_is_one_line_error(expr: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ls", str(RECORDINGS / "pour"), "--no-cache", "--where", expr]) == 1
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and err.startswith("rolldeck ls: error: --where"), err


def test_catalog_reads_summaries_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run = copy_plain_run("pour", tmp_path / "pour")
    (run / "episode_0002.mcap.partial").write_bytes(b"\x89MCAP0\r\n half written")
    (run / "episode_0003.mcap").write_bytes(b"not an mcap at all")
    before = [p.name for p in run.iterdir()]
    rows = {r["file"]: r for r in build_catalog(run)}
    assert rows["episode_0000.mcap"]["status"] == "complete"
    assert (
        rows["episode_0000.mcap"]["reward"] == 100.0 and rows["episode_0000.mcap"]["steps"] == 101
    )
    assert rows["episode_0002.mcap.partial"]["status"] == "incomplete"
    assert rows["episode_0003.mcap"]["status"] == "damaged" and rows["episode_0003.mcap"]["error"]
    assert cache_path(run).exists() and sorted(p.name for p in run.iterdir()) == sorted(before), "nothing written into the run"
    # Cached: a second build opens no episode.
    monkeypatch.setattr(catalog_mod, "episode_row", lambda p: pytest.fail(f"re-read {p}"))
    again = {r["file"]: r for r in build_catalog(run)}
    assert (
        again["episode_0001.mcap"]["seed"] == 1
        and again["episode_0003.mcap"]["status"] == "damaged"
    )


def test_ls_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_plain_run("push_3obj", tmp_path / "runs" / "push_3obj")
    copy_plain_run("pour", tmp_path / "runs" / "pour")
    assert main(["ls", str(tmp_path / "runs"), "--where", "success and reward < 90", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert [(r["run"], r["file"]) for r in got] == [("push_3obj", "episode_0000.mcap")]
    assert main(["ls", str(run.parent), "--columns", "file,extra/spheres_in_target"]) == 0
    assert "3 of 3 episode(s)" in capsys.readouterr().out
    assert main(["ls", str(RECORDINGS / "pour"), "--no-cache", "--where", "reward <"]) == 1
    assert not cache_path(RECORDINGS / "pour").exists()


def test_catalog_rereads_only_new_or_changed_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run = copy_plain_run("push_policy", tmp_path / "push_policy")
    first = build_catalog(run)
    read: list[str] = []
    real = catalog_mod.episode_row
    monkeypatch.setattr(catalog_mod, "episode_row", lambda p: read.append(p.name) or real(p))
    shutil.copy(run / "episode_0000.mcap", run / "episode_0100.mcap")  # a new file
    os.utime(run / "episode_0003.mcap", ns=(1, 1))  # a changed one (its mtime)
    (run / "episode_0005.mcap").unlink()  # a deleted one
    rows = {r["file"]: r for r in build_catalog(run)}
    assert sorted(read) == ["episode_0003.mcap", "episode_0100.mcap"], "unchanged files are not reopened"
    assert len(rows) == len(first) and "episode_0005.mcap" not in rows
    assert rows["episode_0100.mcap"]["seed"] == rows["episode_0000.mcap"]["seed"] == 20
    assert [r["file"] for r in build_catalog(run)] == sorted(rows) and len(read) == 2


def test_read_rows_forks_only_when_asked_or_many(monkeypatch: pytest.MonkeyPatch) -> None:
    paths = sorted((RECORDINGS / "push_policy").glob("*.mcap"))
    serial = catalog_mod.read_rows(paths)  # 12 files: below PARALLEL_MIN_FILES, no pool
    assert len(paths) < catalog_mod.PARALLEL_MIN_FILES
    assert catalog_mod.read_rows(paths, workers=2) == serial  # a real fork pool, same rows
    monkeypatch.setattr(catalog_mod, "worker_pool", lambda *a, **kw: pytest.fail("forked"))
    assert catalog_mod.read_rows(paths) == serial


GROUP_BY = "SELECT task, policy, avg(reward) AS r, count(*) AS n FROM episodes GROUP BY ALL ORDER BY ALL"


def test_sql_aggregates_across_runs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sql", GROUP_BY, str(RECORDINGS), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    rows = [r for d in find_runs([RECORDINGS]) for r in build_catalog(d)]
    groups = sorted({(r["task"], r["policy"]) for r in rows})
    want = []
    for task, policy in groups:
        rewards = [r["reward"] for r in rows if (r["task"], r["policy"]) == (task, policy)]
        n = len(rewards)
        rewards = [x for x in rewards if x is not None]  # SQL's avg skips missing values
        want.append({"task": task, "policy": policy, "r": sum(rewards) / len(rewards), "n": n})
    assert [g["n"] for g in got] == [w["n"] for w in want] and sum(g["n"] for g in got) == 20
    for g, w in zip(got, want, strict=True):
        assert (g["task"], g["policy"]) == (w["task"], w["policy"]) and g["r"] == pytest.approx(w["r"], rel=1e-12)
    assert main(["sql", "SELECT file, reward FROM episodes WHERE seed = 22", str(RECORDINGS / "push_policy"), "--csv"]) == 0
    assert capsys.readouterr().out.splitlines() == ["file,reward", f"episode_0002.mcap,{rows_reward(22)}"]
    assert main(["sql", GROUP_BY, str(RECORDINGS / "pour")]) == 0
    out = capsys.readouterr().out
    assert "pour" in out and "expert" in out and "1 row(s)" in out


def rows_reward(seed: int) -> float:
    (row,) = [r for r in build_catalog(RECORDINGS / "push_policy") if r["seed"] == seed]
    return row["reward"]


@pytest.mark.parametrize(
    ("sql", "message"),
    [
        ("SELECT 1; SELECT 2", "one statement, got 2"),
        ("COPY (SELECT * FROM episodes) TO '{tmp}/out.csv'", "not COPY"),
        ("SELECT * FROM read_csv('{tmp}/secret.csv')", "disabled by configuration"),
        ("SELECT * FROM episodes, read_text('{tmp}/secret.csv')", "disabled by configuration"),
        ("ATTACH '{tmp}/other.db'", "not ATTACH"),
        ("SET enable_external_access = true", "not SET"),
        ("SELECT nope FROM episodes", 'column "nope" not found'),
        ("SELECT * FROM episodes WHERE reward >", "syntax error"),
        ("  ", "empty query"),
    ],
)
def test_sql_refuses_bad_or_unsafe_queries(
    sql: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "secret.csv").write_text("a\n1\n")
    assert main(["sql", sql.format(tmp=tmp_path), str(RECORDINGS / "pour")]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["secret.csv"], "nothing written"


def test_sql_missing_folder(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["sql", "SELECT 1", str(tmp_path / "gone")]) == 1
    assert "no such folder" in capsys.readouterr().err
    with pytest.raises(QueryError):
        query(catalog_mod.catalog_table(RECORDINGS / "pour"), "DELETE FROM episodes")
