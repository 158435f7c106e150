"""RunWriter: manifest contents, atomic rewrites, refusal to clobber other runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from recorder.errors import ManifestError, RunDirError
from recorder.folder_lock import LOCK_NAME
from recorder.run import MANIFEST_NAME, RunWriter, code_version, read_manifest
from tests.fakes.episodes import summary_for, write_episode


def _run_with_episodes(run_dir: Path, n: int) -> RunWriter:
    run = RunWriter(run_dir, {"task": "pour", "episodes": n})
    for i in range(n):
        write_episode(run.episode_path(i), 2, seed=100 + i, episode_index=i)
        run.add_episode(i, summary_for(2, success=i % 2 == 0), seed=100 + i)
    return run


def test_manifest_lists_finished_episodes(tmp_path: Path) -> None:
    run = _run_with_episodes(tmp_path / "run", 2)
    manifest = read_manifest(run.run_dir)
    assert manifest["config"] == {"task": "pour", "episodes": 2}
    assert manifest["seeds"] == [100, 101] and manifest["checkpoints"] == {}
    assert manifest["code_version"] == code_version() != ""
    assert (run.run_dir / LOCK_NAME).is_file(), "the folder is locked while it is written"
    run.close()
    assert [(e["file"], e["success"], e["status"], e["length"]) for e in manifest["episodes"]] == [
        ("episode_0000.mcap", True, "complete", 2),
        ("episode_0001.mcap", False, "complete", 2),
    ]
    assert sorted(p.name for p in run.run_dir.iterdir()) == [
        "episode_0000.mcap",
        "episode_0001.mcap",
        MANIFEST_NAME,
    ]  # no temp file left, and no lock file once closed


def test_refuses_other_runs_and_non_empty_folders(tmp_path: Path) -> None:
    _run_with_episodes(tmp_path / "run", 1)
    with pytest.raises(RunDirError, match="another run"):
        RunWriter(tmp_path / "run", {})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(RunDirError, match="not empty"):
        RunWriter(tmp_path / "other", {})
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunDirError, match="not a folder"):
        RunWriter(tmp_path / "file", {})


def test_resume_keeps_finished_episodes_and_extends_the_run(tmp_path: Path) -> None:
    _run_with_episodes(tmp_path / "run", 2)
    before = (tmp_path / "run" / MANIFEST_NAME).read_bytes()
    run = RunWriter(tmp_path / "run", {"task": "pour", "episodes": 4}, resume=True)
    assert run.resumed and run.listed() == [0, 1] and run.missing(4) == [2, 3]
    assert (tmp_path / "run" / MANIFEST_NAME).read_bytes() == before, "unchanged until an episode lands"
    with pytest.raises(RunDirError, match="never overwritten"):
        run.episode_path(1)
    write_episode(run.episode_path(2), 2)
    run.add_episode(2, summary_for(2), seed=5)
    manifest = read_manifest(run.run_dir)
    assert manifest["config"] == {"task": "pour", "episodes": 4} and manifest["seeds"] == [100, 101, 5]


@pytest.mark.parametrize("config, checkpoints, fragment", [
    ({"task": "push", "episodes": 2}, None, "task: 'pour' -> 'push'"),
    ({"task": "pour", "episodes": 2, "seed": 3}, None, "seed: '(absent)' -> 3"),
    ({"task": "pour", "episodes": 2}, {"slots": "ab"}, "checkpoints"),
])  # fmt: skip
def test_a_resume_of_another_config_is_refused_touching_nothing(
    tmp_path: Path, config: dict, checkpoints: dict | None, fragment: str
) -> None:
    _run_with_episodes(tmp_path / "run", 2)
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    for overwrite in (False, True):
        with pytest.raises(RunDirError, match="different config") as err:
            RunWriter(tmp_path / "run", config, resume=True, overwrite=overwrite, checkpoints=checkpoints)
        assert fragment in str(err.value) and "\n" not in str(err.value)
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before


def test_overwrite_records_into_a_folder_that_holds_no_run(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("mine")
    run = RunWriter(tmp_path / "run", {"task": "push"}, overwrite=True, checkpoints={"slots": "ab"})
    assert not run.resumed and read_manifest(run.run_dir)["checkpoints"] == {"slots": "ab"}
    assert (tmp_path / "run" / "notes.txt").read_text() == "mine"


def test_add_episode_requires_a_finished_file(tmp_path: Path) -> None:
    run = RunWriter(tmp_path / "run", {})
    write_episode(run.episode_path(0), 1, finish=False)
    with pytest.raises(RunDirError, match="no finished episode"):
        run.add_episode(0, summary_for(1), seed=0)
    with pytest.raises(ValueError, match="index"):
        run.episode_path(-1)


def test_bad_manifests_are_refused(tmp_path: Path) -> None:
    run = _run_with_episodes(tmp_path / "run", 1)
    data = json.loads(run.manifest_path.read_text())
    run.manifest_path.write_text(json.dumps({**data, "version": 99}))
    with pytest.raises(ManifestError, match="version 99"):
        read_manifest(run.run_dir)
    for version in ({}, [1], "1", True):  # found by the fuzzer: a dict was a TypeError
        run.manifest_path.write_text(json.dumps({**data, "version": version}))
        with pytest.raises(ManifestError, match="run manifest version"):
            read_manifest(run.run_dir)
    run.manifest_path.write_text("{not json")
    with pytest.raises(ManifestError, match="unreadable"):
        read_manifest(run.run_dir)
    with pytest.raises(ManifestError, match="no run manifest"):
        read_manifest(tmp_path)
