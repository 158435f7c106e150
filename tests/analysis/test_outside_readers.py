"""The files open in other tools as they are: Rerun's MCAP importer and checker."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
pytestmark = pytest.mark.skipif(
    not Path(RERUN).exists(), reason="rerun CLI (rerun-sdk) not installed"
)


def _rerun(*args: str | os.PathLike[str]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "RERUN_ANALYTICS": "off"}
    return subprocess.run(
        [RERUN, *map(str, args)], capture_output=True, text=True, env=env, timeout=120, check=False
    )


def test_rerun_converts_verifies_and_sees_images_pinholes_transforms(
    any_episode_path: Path, tmp_path: Path
) -> None:
    episode_path = any_episode_path
    rrd = tmp_path / "x.rrd"
    result = _rerun("mcap", "convert", episode_path, "-o", rrd)
    assert result.returncode == 0, result.stderr
    result = _rerun("rrd", "verify", rrd)
    assert result.returncode == 0, result.stderr
    printed = _rerun("rrd", "print", "-v", rrd)
    assert printed.returncode == 0, printed.stderr
    out = printed.stdout
    for cam in ("front", "top"):
        assert f"/camera/{cam}/rgb@EncodedImage:blob" in out
        assert f"/camera/{cam}/depth@Image:buffer" in out
        assert f"/camera/{cam}/segmentation@Image:buffer" in out
        assert f"/camera/{cam}/calibration@Pinhole:image_from_camera" in out
    assert "/tf@Transform3D:translation" in out and "/tf@Transform3D:quaternion" in out
    assert "/__mcap_attachments" in out and "rolldeck.episode_summary" in out


def test_rerun_mcap_check_reports_no_problems(any_episode_path: Path) -> None:
    episode_path = any_episode_path
    result = _rerun("mcap", "check", episode_path)
    assert result.returncode == 0, result.stderr
    rows = [
        line.split()
        for line in result.stdout.splitlines()
        if line.strip().startswith(("ok", "warn", "err"))
    ]
    with open(episode_path, "rb") as f:
        channels = make_reader(f).get_summary().channels
    assert len(rows) == len(channels) >= 2 + 4 * 2  # step, tf, 4 streams x 2 cameras (+ /scene)
    assert all(r[0] == "ok" and r[-1] == "—" for r in rows), result.stdout


def test_encoded_rgb_is_the_recorded_image_as_it_is() -> None:
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from analysis.replay import open_episode
    from recorder.convert_images import rgb_from_proto

    path = Path(__file__).resolve().parents[2] / "recordings" / "push_3obj" / "episode_0000.mcap"
    with open_episode(path) as ep:
        fmt, data = ep.encoded_rgb("front", step=7)
        assert fmt == "jpeg" and data[:2] == b"\xff\xd8"
        decoded = rgb_from_proto(CompressedImage(format=fmt, data=data))
        assert np.array_equal(decoded, ep.frame("front", step=7).rgb)
