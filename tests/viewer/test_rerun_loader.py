"""`rerun-importer-rolldeck`: the real `rerun` CLI runs it and saves what it logs.

Rerun skips external importers for extensions it reads itself (`.mcap` among them, see
`viewer.rerun_loader`), so the CLI is shown the episode under a name it does not claim; the
importer reads the file's bytes, not its name.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import POUR, REPO_ROOT

from viewer.rerun_loader import INCOMPATIBLE

BIN = Path(sys.executable).parent
RERUN = shutil.which("rerun") or str(BIN / "rerun")
IMPORTER = BIN / "rerun-importer-rolldeck"
PERCEPTION = REPO_ROOT / "recordings" / "pour_perception" / "episode_0000.mcap"
ENV = {
    **os.environ,
    "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
    "RERUN_ANALYTICS": "off",
}


def _rerun(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [RERUN, *args], capture_output=True, text=True, timeout=180, env=ENV, check=False
    )


def _open_and_save(src: Path, out: Path) -> str:
    """`rerun SRC --save OUT` (no window, a free gRPC port), then `rrd print` of OUT."""
    proc = _rerun(str(src), "--save", str(out), "--port", "0")
    assert proc.returncode == 0, proc.stderr[-2000:]
    verify = _rerun("rrd", "verify", str(out))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    return _rerun("rrd", "print", str(out)).stdout


def test_the_importer_is_installed_on_the_venvs_path() -> None:
    assert IMPORTER.exists(), "pip install -e . installs the console script"


def test_rerun_opens_an_episode_fully_through_the_importer(tmp_path: Path) -> None:
    src = tmp_path / "episode.rolldeck"
    shutil.copy(PERCEPTION, src)
    text = _open_and_save(src, tmp_path / "opened.rrd")
    for expected in (
        "/ - data columns: [AnnotationContext:context]",
        "/world/bodies/panda0_link7 - data columns: [Transform3D:quaternion Transform3D:translation]",
        "/world/bodies/panda0_link7/mesh_0 - data columns: [Mesh3D:",
        "/world/cameras/close/segmentation - data columns: [SegmentationImage:buffer]",
        "/world/cameras/close/depth - data columns: [DepthImage:buffer]",
        "/world/cameras/close/slots - data columns: [SegmentationImage:buffer]",
        "/world/cameras/top - data columns: [Pinhole:",
        "/affordance_probs - data columns: [SeriesLines:names]",
        "/latents/conv_vae/mean - data columns: [Scalars:scalars]",
        "/viewport - data columns: [ViewportBlueprint:",
    ):
        assert expected in text, expected
    # image buffers hold every byte of their format: 61 steps x 64 x 64 x (2 for uint16
    # ids and for uint16 millimetre depth); sending uint16 elements as the byte buffer once
    # narrowed each to one byte, which `rrd verify` accepts and the viewer refuses to draw
    for entity, archetype, item in (("segmentation", "SegmentationImage", 2),
                                    ("slots", "SegmentationImage", 2), ("depth", "DepthImage", 2)):
        line = next(ln for ln in text.splitlines()
                    if f"/world/cameras/close/{entity} - data columns: [{archetype}:buffer]" in ln)
        size = line.split(" rows (")[1].split(")")[0]
        kib = float(size.split()[0]) * (1024 if size.endswith("MiB") else 1)
        assert kib * 1024 >= 61 * 64 * 64 * item, line  # fmt: skip
    timelines = _rerun("rrd", "print", "-vv", "--entity", "/reward", str(tmp_path / "opened.rrd"))
    assert "index_name: sim_time" in timelines.stdout and "index_name: step" in timelines.stdout


def test_files_of_other_tools_are_left_to_other_importers(tmp_path: Path) -> None:
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with other.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="someone-else")
        schema = w.register_schema("Note", "jsonschema", b"{}")
        channel = w.register_channel("/note", "json", schema)
        w.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    text_file = tmp_path / "notes.txt"
    text_file.write_text("hello\n")
    for path in (other, text_file, tmp_path / "missing.mcap", tmp_path):
        proc = subprocess.run(
            [str(IMPORTER), str(path), "--recording-id", "r"], capture_output=True, timeout=120
        )
        assert proc.returncode == INCOMPATIBLE, (path, proc.stderr)
        assert proc.stdout == b"", path
    # and through Rerun itself: a foreign MCAP under an unclaimed name is refused by all importers
    renamed = tmp_path / "other.bin"
    shutil.copy(other, renamed)
    proc = _rerun(str(renamed), "--save", str(tmp_path / "none.rrd"), "--port", "0")
    assert (
        not (tmp_path / "none.rrd").exists()
        or "world/bodies" not in _rerun("rrd", "print", str(tmp_path / "none.rrd")).stdout
    )


def test_a_damaged_episode_is_one_line_on_stderr(tmp_path: Path) -> None:
    data = (POUR / "episode_0000.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    proc = subprocess.run([str(IMPORTER), str(cut)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.startswith("rerun-importer-rolldeck: ") and proc.stderr.count("\n") == 1
    assert proc.stdout == ""


def test_an_mcap_named_episode_opens_fully_through_the_pipe(tmp_path: Path) -> None:
    out = tmp_path / "piped.rrd"
    importer = subprocess.Popen([str(IMPORTER), str(PERCEPTION)], stdout=subprocess.PIPE, env=ENV)
    proc = subprocess.run(
        [RERUN, "-", "--save", str(out), "--port", "0"],
        stdin=importer.stdout,
        capture_output=True,
        timeout=180,
        env=ENV,
        check=False,
    )
    assert importer.wait(timeout=60) == 0 and proc.returncode == 0, proc.stderr[-2000:]
    text = _rerun("rrd", "print", str(out)).stdout
    assert "/world/bodies/panda0_link7/mesh_0 - data columns: [Mesh3D:" in text
