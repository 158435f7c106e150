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


# -- bad input found by an outside check: one line, non-zero, nothing written ---


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--episodes", "1000000000000"], "episodes must be in 1..1,000,000"),
        (["--seed", "-1"], "--seed must be in 0.."),
        (["--rerun", "save", "--rerun-target", "/nonexistent/dir/x.rrd"], "no folder /nonexistent/dir"),
        (["--checkpoint", "foo=a.pt", "--encoder", "slots"], "unknown model(s) foo"),
        (["--checkpoint", "slots=a.pt"], "--checkpoint without --encoder"),
        (["--objects", "2"], "--objects is a push option"),
    ],
)
def test_bad_record_flags_are_refused_before_anything_is_written(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert cli.main(["record", "--task", "pour", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_deep_json_and_bad_manifest_entries_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    run = tmp_path / "run"
    run.mkdir()
    manifest = json.loads((RECORDINGS / "push_1obj" / "run.json").read_text())
    (run / "episode_0000.mcap").write_bytes((RECORDINGS / "push_1obj" / "episode_0000.mcap").read_bytes())
    for bad, text in ((dict(manifest, episodes=[1, 2]), "is not an object"),
                      ("[" * 100_000 + "]" * 100_000, "nested too deeply")):  # fmt: skip
        (run / "run.json").write_text(bad if isinstance(bad, str) else json.dumps(bad))
        for command in (["check", str(run)], ["info", str(run)], ["ls", str(run), "--no-cache"]):
            code = cli.main(command)
            err = capsys.readouterr().err
            assert code == 1 and text in err and len(err.strip().splitlines()) == 1, (command, err)


def test_named_pipes_are_refused_not_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    fifo = tmp_path / "x.mcap"
    os.mkfifo(fifo)
    for command in ("info", "check"):
        assert cli.main([command, str(fifo)]) == 1  # returns at once: nothing opens the pipe
        assert "neither a regular file nor a folder" in capsys.readouterr().err


def test_export_of_a_recording_missing_frames_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from recorder.mcap_sink import EpisodeWriter
    from tests.fakes.episodes import make_info, make_records, make_scene, summary_for

    info, scene = make_info(cameras=("front", "top")), make_scene()
    path = tmp_path / "episode_0000.mcap"
    with EpisodeWriter(path, info, scene) as writer:
        for i, (step, poses, frames) in enumerate(make_records(info, scene, 3)):
            writer.write_step(step, poses, frames if i < 2 else frames[:1])  # killed mid-step
        writer.finish(summary_for(3))
    out = tmp_path / "x.rrd"
    assert cli.main(["export-rrd", str(path), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "camera 'top' has 2 frames for 3 steps" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_links_with_absurd_numbers_are_not_links() -> None:
    from analysis.links import parse_episode_path

    assert parse_episode_path("/episode/run/0/" + "9" * 5000) is None
    assert parse_episode_path("/episode/run/3/12") is not None


def test_ls_of_a_run_whose_only_episode_is_damaged_lists_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "episode_0000.mcap").write_bytes(b"\x89MCAP0\r\n not really")
    assert cli.main(["ls", str(run), "--no-cache"]) == 0
    out = capsys.readouterr().out
    assert "damaged" in out and "unknown column" not in out


def test_the_port_check_does_not_count_a_stopped_servers_connections() -> None:
    import socket

    from viewer.app import check_port_free
    from viewer.errors import PortInUseError

    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        with pytest.raises(PortInUseError):
            check_port_free("127.0.0.1", port)  # a listening server is still detected
        client = socket.create_connection(("127.0.0.1", port))
        conn, _ = server.accept()
        conn.close()  # the server side closes first: its end goes to TIME_WAIT
        client.close()
    check_port_free("127.0.0.1", port)  # free again at once, as the viewer binds it
