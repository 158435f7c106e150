"""`rolldeck check` on MCAP files that are sound but not episodes (training runs), and on a
run folder holding one."""

from __future__ import annotations

import shutil
from pathlib import Path

from recorder.training_run import TrainingRunWriter
from tests.faults import RECORDINGS, rolldeck


def _training_run(path: Path, epochs: int = 3) -> Path:
    with TrainingRunWriter(path, {"model": "mlp_vae"}) as log:
        for e in range(1, epochs + 1):
            log.log(e, {"train/loss": 1.0 / e, "val/loss": 2.0 / e})
        return log.finish()


def test_a_healthy_training_run_is_named_for_what_it_is(tmp_path: Path) -> None:
    path = _training_run(tmp_path / "vae.train.mcap")
    proc = rolldeck("check", path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "a training run recording (3 epoch(s), model mlp_vae), not an episode" in proc.stdout
    assert "damaged" not in proc.stdout + proc.stderr


def test_a_damaged_training_run_is_still_damaged(tmp_path: Path) -> None:
    path = _training_run(tmp_path / "vae.train.mcap")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    proc = rolldeck("check", path)
    assert proc.returncode == 1 and "damaged or truncated" in proc.stdout + proc.stderr


def test_a_run_folder_with_a_training_run_beside_its_episodes_checks_clean(tmp_path: Path) -> None:
    run = tmp_path / "pour"
    shutil.copytree(RECORDINGS / "pour", run)
    _training_run(run / "vae.train.mcap")
    proc = rolldeck("check", run)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "vae.train.mcap: a training run recording" in proc.stdout
