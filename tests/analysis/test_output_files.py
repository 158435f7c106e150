"""Outputs written all or nothing: an interrupted write leaves the old files whole."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis import output_files
from analysis.errors import AnalysisError
from analysis.output_files import replace_files, replace_folder


def _contents(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_replace_folder_swaps_the_whole_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exchange: bool
) -> None:
    if not exchange:
        monkeypatch.setattr(output_files, "_exchange", lambda a, b: False)
    out = tmp_path / "rep"
    replace_folder(out, {"metrics.json": "A", "report.html": "A"})
    replace_folder(out, {"metrics.json": "B", "report.html": "B"})
    assert _contents(out) == {"metrics.json": "B", "report.html": "B"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"], "no temporary folder left"


def test_an_interrupted_report_leaves_the_old_one_whole(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "rep"
    replace_folder(out, {"metrics.json": "A", "report.html": "A"})
    real = output_files._write

    def killed_on_the_second_file(path: Path, content: str | bytes) -> None:
        if "report.html" in path.name:
            raise KeyboardInterrupt
        real(path, content)

    monkeypatch.setattr(output_files, "_write", killed_on_the_second_file)
    with pytest.raises(KeyboardInterrupt):
        replace_folder(out, {"metrics.json": "B", "report.html": "B"})
    assert _contents(out) == {"metrics.json": "A", "report.html": "A"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"], "the unfinished folder is removed"
    with pytest.raises(KeyboardInterrupt):
        replace_files(tmp_path, {"metrics.json": "B", "report.html": "B"})
    assert not list(tmp_path.glob("*.tmp")) and not (tmp_path / "metrics.json").exists()


def test_a_folder_with_other_files_is_refused_untouched(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(AnalysisError, match="holds other files \\(notes.txt\\)"):
        replace_folder(tmp_path, {"metrics.json": "B"})
    assert _contents(tmp_path) == {"notes.txt": "mine"}
    (tmp_path / "file").write_text("x")
    with pytest.raises(AnalysisError, match="not a folder"):
        replace_folder(tmp_path / "file", {"metrics.json": "B"})


def test_replace_files_keeps_the_folders_other_files(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    replace_files(tmp_path, {"results.json": "A", "report.html": "A"})
    replace_files(tmp_path, {"results.json": "B", "report.html": "B"})
    assert _contents(tmp_path) == {"notes.txt": "mine", "report.html": "B", "results.json": "B"}


def test_a_second_writer_of_the_same_output_is_refused_untouched(tmp_path: Path) -> None:
    from recorder.errors import FolderLockedError  # noqa: PLC0415
    from tests.faults import hold  # noqa: PLC0415

    out = tmp_path / "rep"
    replace_folder(out, {"metrics.json": "A"})
    holder = hold(["import time; from recorder.folder_lock import FolderLock; "
                   f"l = FolderLock.of_output({str(out)!r}); print('ready', flush=True); time.sleep(600)"])
    try:
        with pytest.raises(FolderLockedError, match=f"pid {holder.pid}"):
            replace_folder(out, {"metrics.json": "B"})
    finally:
        holder.kill()
        holder.wait()
    assert _contents(out) == {"metrics.json": "A"}
    replace_folder(out, {"metrics.json": "C"})  # the holder's SIGKILL freed it
    assert _contents(out) == {"metrics.json": "C"}
