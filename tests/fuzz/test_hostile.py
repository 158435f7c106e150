"""Hostile strings in episode metadata and manifests, through every command and the viewer's catalog."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from pipelines.cli import BUG_EXIT, main
from tests.fuzz.hostile import FILTERS, LIVE_MARKUP, RAW_CONTROL, write_hostile_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("hostile")
    return write_hostile_run(root / "a"), write_hostile_run(root / "b", episodes=2, num_steps=5)


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def _clean_exit(argv: list[str]) -> tuple[int, str, str]:
    code, out, err = _run(argv)
    assert code != BUG_EXIT and "Traceback" not in err, (argv, err[-2000:])
    assert code == 0 or len(err.strip().splitlines()) == 1, (argv, err)
    for text in (out, err):
        found = RAW_CONTROL.search(text)
        assert found is None, (argv, repr(text[max(0, found.start() - 40) : found.end() + 40]))
    return code, out, err


def _commands(a: Path, b: Path, out: Path) -> list[list[str]]:
    ep = str(a / "episode_0000.mcap")
    return [
        ["info", str(a)],
        ["info", ep],
        ["info", ep, "--json"],
        ["check", str(a)],
        ["check", str(a), "--deep"],
        ["ls", str(a), "--no-cache"],
        ["ls", str(a), "--json", "--no-cache"],
        ["sql", "SELECT * FROM episodes", str(a), "--no-cache"],
        ["sql", "SELECT * FROM episodes", str(a), "--csv", "--no-cache"],
        ["sql", "SELECT * FROM episodes", str(a), "--json", "--no-cache"],
        ["report", str(a), "-o", str(out / "report"), "--no-progress"],
        ["compare", str(a), str(b), "--no-progress"],
        ["compare", str(a), str(b), "--json", "--no-progress"],
        ["export-rrd", ep, "-o", str(out / "x.rrd")],
    ]


def test_every_command_exits_cleanly_and_prints_no_control_character(runs: tuple[Path, Path],
                                                                     tmp_path: Path) -> None:  # fmt: skip
    a, b = runs
    codes = [(argv, _clean_exit(argv)[0]) for argv in _commands(a, b, tmp_path)]
    failed = [argv for argv, code in codes if code != 0 and argv[0] != "compare"]
    assert not failed, failed  # compare may refuse (nothing pairs); every other command reads them


def test_the_report_holds_no_live_markup(runs: tuple[Path, Path], tmp_path: Path) -> None:
    a, _ = runs
    code, _, err = _clean_exit(["report", str(a), "-o", str(tmp_path / "report"), "--no-progress"])
    assert code == 0, err
    documents = [p for p in (tmp_path / "report").rglob("*") if p.suffix in (".html", ".md")]
    assert documents
    for path in documents:
        text = path.read_text()
        assert LIVE_MARKUP.search(text) is None, (path, LIVE_MARKUP.search(text))
        assert RAW_CONTROL.search(text) is None, path
        assert "&lt;script&gt;window.__pwned=1&lt;/script&gt;" in text or path.suffix == ".md"


@pytest.mark.parametrize("where", FILTERS)
def test_hostile_filters_are_refused_or_answered_in_bounds(runs: tuple[Path, Path], where: str) -> None:
    a, _ = runs
    code, out, err = _clean_exit(["ls", str(a), "--where", where, "--no-cache"])
    if code == 0:
        shown = re.search(r"(\d+) of (\d+) episode", out)
        assert shown is not None and int(shown.group(1)) <= int(shown.group(2)) == 2, out
    assert "root:" not in out + err  # nothing of /etc/passwd


def test_the_viewer_catalog_escapes_every_recorded_string(runs: tuple[Path, Path]) -> None:
    from viewer.catalog import Catalog, markdown_table

    catalog = Catalog([runs[0]])
    table = markdown_table(catalog.entries)
    assert "pwned" in table  # the strings are shown, as text
    assert LIVE_MARKUP.search(table) is None, LIVE_MARKUP.search(table)
    assert "](javascript:" not in table and "![x](" not in table
    assert RAW_CONTROL.search(table) is None
