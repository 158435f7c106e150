"""Recorded strings reach the terminal (`ls`, `sql`, `sql --csv`, errors) with no escape sequence."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from rolldeck_test_helpers import run_cli

from analysis.terminal_text import terminal_text
from analysis.where import select
from recorder.mcap_sink import EpisodeWriter
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for

CLIPBOARD = "\x1b]52;c;ZXZpbA==\x07"  # OSC 52: set the clipboard to "evil"
HYPERLINK = "\x1b]8;;http://x\x07link\x1b]8;;\x07"  # OSC 8: a hidden link
EVIL = f"bc{CLIPBOARD}{HYPERLINK}\x1b[2J\u202eevil\x9b31m[link=http://y]m[/link]"
RAW = ("\x1b", "\x07", "\u202e", "\x9b")


def test_terminal_text_escapes_controls_and_bidi_visibly() -> None:
    assert terminal_text("\x1b[2J") == "\\x1b[2J"
    assert terminal_text("a\tb\nc\r\x00\x7f\x85\x9b") == "a\\x09b\\x0ac\\x0d\\x00\\x7f\\x85\\x9b"
    bidi = "\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069"
    assert terminal_text(bidi) == "".join(f"\\u{ord(c):04x}" for c in bidi)
    assert terminal_text("pour: 40 % über ✓ \\x") == "pour: 40 % über ✓ \\x", "other text unchanged"
    assert terminal_text(12.5) == "12.5" and terminal_text(None) == "None"


@pytest.fixture(scope="module")
def evil_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run whose one episode has a policy name and a summary key full of escapes."""
    run = tmp_path_factory.mktemp("evil") / "run"
    run.mkdir()
    info = dataclasses.replace(make_info(), policy=EVIL)
    scene = make_scene()
    with EpisodeWriter(run / "episode_0000.mcap", info, scene) as writer:
        for step, poses, frames in make_records(info, scene, 3):
            writer.write_step(step, poses, frames)
        writer.finish(dataclasses.replace(summary_for(3), extra={f"k{CLIPBOARD}\u202e": 1.0}))
    return run


def _no_raw(text: str) -> None:
    for ch in RAW:
        assert ch not in text, f"raw {ch!r} in {text!r}"


@pytest.mark.parametrize(
    "args",
    [
        ["ls", "{run}", "--columns", "file,policy"],
        ["ls", "{run}", "--columns", "file,policy", "--where", "policy LIKE 'bc%'"],
        ["ls", "{run}", "--json", "--columns", "policy"],
        ["sql", "SELECT policy, * FROM episodes", "{run}"],
        ["sql", "SELECT policy, * FROM episodes", "{run}", "--csv"],
        ["sql", "SELECT policy, * FROM episodes", "{run}", "--json"],
    ],
)
def test_recorded_escapes_are_not_printed_raw(evil_run: Path, args: list[str]) -> None:
    result = run_cli(*(a.format(run=evil_run) for a in args), "--no-cache")
    assert result.returncode == 0, result.stderr
    _no_raw(result.stdout)
    _no_raw(result.stderr)
    if "--json" in args:  # JSON keeps the value (escaped by the JSON encoder), not a rendering
        (row,) = json.loads(result.stdout)
        assert row["policy"] == EVIL
    else:
        assert "\\x1b]52;c;ZXZpbA==\\x07" in result.stdout and "\\u202eevil" in result.stdout
        assert "[link=http://y]m[/link]" in result.stdout, "not taken for rich markup"


@pytest.mark.parametrize(
    "args",
    [
        ["sql", "SELECT CAST(policy AS INT) FROM episodes", "{run}"],
        ["ls", "{run}", "--where", "policy::INT > 0"],
        ["ls", "{run}", "--columns", "nope"],
    ],
)
def test_errors_quoting_recorded_text_are_escaped(evil_run: Path, args: list[str]) -> None:
    result = run_cli(*(a.format(run=evil_run) for a in args), "--no-cache")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert len(result.stderr.splitlines()) == 1, result.stderr
    _no_raw(result.stderr)


def test_filters_over_quoted_column_names_still_work() -> None:
    rows = [{"file": "a", "extra/score:cube_0": 0.7}, {"file": "b", "extra/score:cube_0": 0.2}]
    assert select(rows, '"extra/score:cube_0" > 0.5') == [rows[0]]
