"""`rolldeck train` on a full disk or into a read-only folder: one line naming the file, exit 1,
nothing half-written (record and export-rrd: their own test files)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults import RECORDINGS, error_line, read_only_method, rolldeck, rolldeck_read_only

TRAIN = ["train", "vae", "--kind", "mlp", "--runs", str(RECORDINGS / "push_policy"), "--camera", "top",
         "--resolution", "16", "--epochs", "2"]


@pytest.mark.parametrize(("limit", "failing"), [(300, "m.train.mcap.partial"), (3000, "m.pt")],
                         ids=["training-log", "checkpoint"])
def test_a_full_disk_stops_training_in_one_line_naming_the_file(tmp_path: Path, limit: int, failing: str) -> None:
    proc = rolldeck(*TRAIN, "--out", tmp_path / "m.pt", fsize=limit)
    assert proc.returncode == 1, proc.stderr
    assert f"{tmp_path / failing}: File too large" in error_line(proc.stderr)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert not (tmp_path / "m.pt").exists() and all(not n.endswith(".tmp") and not n.endswith(".lock") for n in left)
    for name in left:  # at most the log of the epochs trained, recognisably unfinished
        assert name == "m.train.mcap.partial" and (tmp_path / name).stat().st_size > 0


def test_a_read_only_folder_stops_training_in_one_line(tmp_path: Path) -> None:
    proc = rolldeck_read_only(tmp_path, *TRAIN, "--out", tmp_path / "m.pt")
    assert proc.returncode == 1, proc.stderr
    line = error_line(proc.stderr)
    assert str(tmp_path) in line, line
    if read_only_method() == "bind-mount":
        assert "Read-only file system" in line
    assert list(tmp_path.iterdir()) == []
