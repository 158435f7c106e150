"""`rolldeck info` / `rolldeck check` through the real CLI, bad inputs, and a SIGKILLed run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rolldeck_test_helpers import REPO, make_foreign_mcap, make_newer_schema_episode, run_cli

from analysis.replay import open_episode, open_run
from recorder import schema
from recorder.run import read_manifest


def _one_clean_line(result: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_info_and_check_on_a_sound_episode(episode_path: Path) -> None:
    result = run_cli("info", episode_path)
    assert result.returncode == 0, result.stderr
    assert "[complete]" in result.stdout and "/camera/top/rgb" in result.stdout
    assert "success, reward 75" in result.stdout
    facts = json.loads(run_cli("info", episode_path, "--json").stdout)
    assert facts["steps"] == 40 and facts["topics"]["/rolldeck/step"]["count"] == 40
    assert facts["outcome"]["success"] is True and facts["size_bytes"] > 0
    result = run_cli("check", episode_path)
    assert (result.returncode, result.stderr) == (0, ""), result.stderr
    assert "1 episode(s) OK" in result.stdout


def test_check_reports_inconsistent_episode(tmp_path: Path) -> None:
    from recorder.mcap_sink import EpisodeWriter
    from tests.fakes.episodes import make_info, make_records, make_scene, summary_for

    info, scene = make_info(), make_scene()
    with EpisodeWriter(tmp_path / "gap.mcap", info, scene) as writer:
        for step, poses, frames in make_records(info, scene, 4):
            if step.index == 2:
                step.index = 7  # a gap in the step indices
            writer.write_step(step, poses, frames if step.index != 3 else ())  # a missing frame
        writer.finish(summary_for(5))
    result = run_cli("check", tmp_path / "gap.mcap")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert (
        "not contiguous" in result.stderr
        and "/camera/front/rgb: 3 messages for 4 steps" in result.stderr
    )
    assert "summary says 5 steps" in result.stderr


@pytest.mark.parametrize(
    "kind", ["missing", "empty", "random", "truncated", "directory", "foreign", "newer"]
)
def test_bad_inputs_get_one_line_and_exit_1(
    kind: str, tmp_path: Path, episode_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / f"{kind}.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(os.urandom(4096))
    elif kind == "truncated":
        path.write_bytes(episode_path.read_bytes()[:30_000])
    elif kind == "directory":
        path = tmp_path / "somedir"
        path.mkdir()
    elif kind == "foreign":
        make_foreign_mcap(path)
    elif kind == "newer":
        make_newer_schema_episode(path, monkeypatch)
    before = path.read_bytes() if path.is_file() else None
    for command in ("info", "check"):
        result = run_cli(command, path)
        assert result.returncode == 1, (command, result.stdout, result.stderr)
        line = _one_clean_line(result)
        assert str(path.name) in line
    if before is not None:
        assert path.read_bytes() == before  # nothing modified
    if kind == "newer":
        assert f"schema version {max(schema.KNOWN_SCHEMA_VERSIONS) + 1}" in line


def test_usage_errors_exit_2(episode_path: Path) -> None:
    for args in (("info",), ("check", episode_path, "--bogus"), ("frobnicate",)):
        result = run_cli(*args)
        assert result.returncode == 2, args
        _one_clean_line(result)


_CHILD = textwrap.dedent("""
    import sys
    from recorder.mcap_sink import EpisodeWriter
    from recorder.run import RunWriter
    from tests.fakes.episodes import make_info, make_records, make_scene, summary_for

    run = RunWriter(sys.argv[1], {"task": "pour", "episodes": 3})
    scene = make_scene()
    for i in range(3):
        info = make_info(seed=10 + i, episode_index=i)
        writer = EpisodeWriter(run.episode_path(i), info, scene, chunk_size=8192)
        steps = make_records(info, scene, 10**6 if i == 2 else 6)
        for n, (step, poses, frames) in enumerate(steps):
            writer.write_step(step, poses, frames)
            if i == 2 and n == 40:
                print("MID-EPISODE", flush=True)
        writer.finish(summary_for(6))
        run.add_episode(i, summary_for(6), seed=10 + i)
""")


def test_sigkill_mid_episode_keeps_finished_episodes(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(run_dir)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "MID-EPISODE"
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    from recorder.folder_lock import is_lock_file  # a killed writer's lock file stays, unlocked

    names = sorted(p.name for p in run_dir.iterdir() if not is_lock_file(p.name))
    assert names == [
        "episode_0000.mcap",
        "episode_0001.mcap",
        "episode_0002.mcap.partial",
        "run.json",
    ]
    manifest = read_manifest(run_dir)
    assert [e["file"] for e in manifest["episodes"]] == ["episode_0000.mcap", "episode_0001.mcap"]
    run = open_run(run_dir)
    assert [ep.summary.length for ep in run.episodes()] == [6, 6]
    with open_episode(run.incomplete_paths[0]) as ep:
        assert ep.summary is None and not ep.complete and ep.num_steps >= 1
    info = json.loads(run_cli("info", run_dir, "--json").stdout)
    assert (info["complete"], info["incomplete"], info["successes"]) == (2, 1, 2)
    assert [e["status"] for e in info["episodes"]] == ["complete", "complete", "incomplete"]
    text = run_cli("info", run_dir).stdout
    assert "episode_0002.mcap.partial" in text and "INCOMPLETE" in text
    result = run_cli("check", run_dir)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert (
        result.stderr.count("\n") == 1 and "episode_0002.mcap.partial: incomplete" in result.stderr
    )
    assert run_cli("check", run_dir / "episode_0001.mcap").returncode == 0
