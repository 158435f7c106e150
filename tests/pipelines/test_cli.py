"""The CLI's two phases and its one exit-code table."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines import cli
from pipelines.cli_parsers import Command

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"


def _run_with(monkeypatch: pytest.MonkeyPatch, entry_error: BaseException) -> int:
    """Runs `rolldeck info` with its entry point replaced by one that raises."""

    def boom(options: object) -> int:
        raise entry_error

    monkeypatch.setattr(Command, "run", lambda self, options: boom(options))
    return cli.main(["info", str(RECORDINGS / "pour")])


def test_a_bug_shows_its_traceback_and_its_own_exit_code(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run_with(monkeypatch, ValueError("operands could not be broadcast")) == cli.BUG_EXIT
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error (a bug, not your input)" in err


@pytest.mark.parametrize(
    ("error", "code"),
    [
        ("pipelines.errors:UsageError", 2),
        ("pipelines.errors:PipelineError", 1),
        ("analysis.errors:AnalysisError", 1),
        ("recorder.errors:CorruptEpisodeError", 1),
        ("viewer.errors:EpisodeSelectionError", 2),
        ("builtins:FileNotFoundError", 1),
    ],
)
def test_known_errors_are_one_line_with_the_tables_code(
    error: str, code: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import importlib

    module, name = error.split(":")
    exc = getattr(importlib.import_module(module), name)("what went wrong")
    assert _run_with(monkeypatch, exc) == code
    err = capsys.readouterr().err
    assert err == "rolldeck info: error: what went wrong\n"


def test_bad_options_are_usage_errors_and_a_closed_pipe_is_quiet(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["view", str(RECORDINGS / "pour"), "--time", "1", "--step", "2"]) == 2
    assert capsys.readouterr().err == "rolldeck view: error: give --time or --step, not both\n"
    assert _run_with(monkeypatch, BrokenPipeError()) == 0
    assert capsys.readouterr().err == ""
