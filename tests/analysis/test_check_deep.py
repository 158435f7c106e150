"""`check --deep` decodes every message; every `check` compares run.json with the files."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from perception_helpers import copy_plain_run

from pipelines.cli import main
from tests.fakes.mutants import garbage, rewrite


def _check(capsys: pytest.CaptureFixture[str], path: Path, *flags: str) -> tuple[int, str]:
    code = main(["check", str(path), *flags])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out.err


def _image(rgb: np.ndarray) -> bytes:
    return CompressedImage(data=cv2.imencode(".png", rgb)[1].tobytes(), format="png").SerializeToString()


@pytest.mark.parametrize("edit, fragment", [
    (lambda data: garbage(1, len(data)), "undecodable"),
    (lambda data: CompressedImage(data=garbage(2, 500), format="png").SerializeToString(), "undecodable"),
    (lambda data: _image(np.zeros((32, 40, 3), np.uint8)), "32x40x3, its calibration says 48x48x3"),
], ids=["random-bytes", "garbage-png", "wrong-size"])  # fmt: skip
def test_deep_finds_payloads_with_valid_crcs_that_a_plain_check_passes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit, fragment: str
) -> None:
    run = copy_plain_run("pour", tmp_path / "run")
    episode = run / "episode_0001.mcap"
    original = episode.with_suffix(".orig")
    episode.rename(original)
    rewrite(original, episode, payload=lambda topic, k, data: edit(data) if topic == "/camera/top/rgb" and k == 7 else data)
    original.unlink()
    assert _check(capsys, run) == (0, "")  # CRCs, structure, counts: all fine
    code, err = _check(capsys, run, "--deep")
    assert code == 1 and "episode_0001.mcap: " in err and fragment in err, err


def test_deep_passes_a_sound_copy_and_compares_slots_with_the_camera(tmp_path: Path, capsys) -> None:
    run = copy_plain_run("pour_perception", tmp_path / "run")
    assert _check(capsys, run, "--deep")[0] == 0
    episode = run / "episode_0000.mcap"
    original = episode.with_suffix(".orig")
    episode.rename(original)
    rewrite(original, episode, metadata=lambda name, meta: {**meta, "cameras": meta["cameras"].replace('"width": 64', '"width": 60')}
            if name == "rolldeck.episode" else meta)  # fmt: skip
    original.unlink()
    code, err = _check(capsys, run, "--deep")
    assert code == 1 and "metadata says 60x64, calibration 64x64" in err, err


def test_every_check_compares_the_manifest_with_the_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_plain_run("pour", tmp_path / "run")
    manifest = json.loads((run / "run.json").read_text())
    manifest["episodes"][1]["seed"] = 7
    manifest["episodes"][0]["reward"] = 12.5
    manifest["config"]["task_config"]["resolution"] = 64
    (run / "run.json").write_text(json.dumps(manifest))
    code, err = _check(capsys, run)
    assert code == 1
    assert "run.json says of episode_0000.mcap: reward 12.5 (file: 100.0); task_config.resolution 64 (file: 48)" in err
    assert "run.json says of episode_0001.mcap: seed 7 (file: 1)" in err


def test_every_command_warns_of_listed_episodes_that_are_gone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_plain_run("pour", tmp_path / "run")
    (run / "episode_0001.mcap").unlink()
    for argv in (["info", str(run)], ["ls", str(run)], ["report", str(run), "-o", str(tmp_path / "rep"), "--no-progress"]):
        from analysis import replay  # noqa: PLC0415

        replay._warned.clear()
        assert main(argv) == 0, argv
        err = capsys.readouterr().err
        assert "warning: " in err and "run.json lists 1 episode(s) whose file is gone (episode_0001.mcap)" in err, argv
    code, err = _check(capsys, run)
    assert code == 1 and "run.json lists episode_0001.mcap, which is missing" in err and "warning" not in err
