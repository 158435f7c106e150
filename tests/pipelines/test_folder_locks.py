"""Every writing command takes its folder's lock first: a second writer is refused in one
line naming the first one's pid, and writes nothing (record: tests/pipelines/test_record.py)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from tests.faults import RECORDINGS, error_line, hold, rolldeck


def _hold(method: str, path: Path):  # noqa: ANN202 (a Popen)
    code = ("import time; from recorder.folder_lock import FolderLock; "
            f"lock = FolderLock.{method}({str(path)!r}); print('ready', flush=True); time.sleep(600)")
    return hold([code])


@pytest.mark.parametrize(("command", "method"), [
    (["annotate", str(RECORDINGS / "pour"), "--encoder", "slots", "--out", "{out}"], "of_folder"),
    (["train", "vae", "--kind", "mlp", "--runs", str(RECORDINGS / "push_policy"), "--camera", "top",
      "--resolution", "16", "--epochs", "1", "--out", "{out}.pt"], "of_output"),
    (["experiment", "vae-objects", "--quick", "--out", "{out}"], "of_folder"),
    (["report", str(RECORDINGS / "pour"), "--no-progress", "-o", "{out}"], "of_output"),
], ids=["annotate", "train", "experiment", "report"])  # fmt: skip
def test_a_second_writer_is_refused_naming_the_first(tmp_path: Path, command: list[str], method: str) -> None:
    out = tmp_path / "out"
    args = [a.format(out=out) for a in command]
    target = Path(args[-1])
    if method == "of_folder":
        target.mkdir()
    holder = _hold(method, target)
    try:
        proc = rolldeck(*args)
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert proc.returncode == 1, proc.stderr
    line = error_line(proc.stderr)
    assert f"pid {holder.pid}" in line and str(target) in line, line
    if method == "of_folder":
        assert sorted(os.listdir(target)) == [".rolldeck.lock"], "the refused writer wrote nothing"
    else:
        assert not target.exists(), "the refused writer wrote nothing"
