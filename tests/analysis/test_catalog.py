"""The episode catalog (from MCAP summaries) and `rolldeck ls --where`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from perception_helpers import RECORDINGS, copy_plain_run

from analysis import catalog as catalog_mod
from analysis.catalog import build_catalog, cache_path
from analysis.where import FilterSyntaxError, select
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
    ],
)
def test_where_rejects_bad_or_unsafe_input(expr: str) -> None:
    with pytest.raises(FilterSyntaxError):
        select(ROWS, expr)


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
