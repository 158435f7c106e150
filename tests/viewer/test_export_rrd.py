"""`rolldeck export-rrd` and the Rerun sink: the files pass `rerun rrd verify`."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import POUR, REPO_ROOT

from recorder.errors import WriterStateError
from recorder.records import EpisodeSummary
from recorder.rerun_sink import RerunSink
from recorder.sink import Sink
from tests.fakes.episodes import make_info, make_records, make_scene

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def _verify(path: Path) -> None:
    proc = subprocess.run(
        [RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO_ROOT,
    )


def _contents(path: Path) -> str:
    """`rerun rrd print`: one line per chunk, naming its entity and archetype columns."""
    proc = subprocess.run(
        [RERUN, "rrd", "print", str(path)], capture_output=True, text=True, timeout=120
    )
    return proc.stdout


def test_export_of_an_episode_with_perception_verifies(
    perception_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "ep.rrd"
    proc = _cli("export-rrd", str(perception_run / "episode_0000.mcap"), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "101 steps" in proc.stdout
    _verify(out)
    text = _contents(out)
    for expected in (
        "/ - data columns: [AnnotationContext:context]",
        "/world/bodies/panda0_link7 - data columns: [Transform3D:quaternion Transform3D:translation]",
        "/world/bodies/panda0_link7/mesh_0 - data columns: [Mesh3D:",
        "/world/cameras/front/segmentation - data columns: [SegmentationImage:buffer]",
        "/world/cameras/front/slots - data columns: [SegmentationImage:buffer]",
        "/world/cameras/top/depth - data columns: [DepthImage:buffer]",
        "/world/cameras/front - data columns: [Pinhole:",
        "/reward - data columns: [Scalars:scalars]",
        "/affordances/slot_2 - data columns: [BarChart:values]",
        "/latents/mlp_vae/mean - data columns: [Scalars:scalars]",
        "/latents/mlp_vae/reconstruction - data columns: [Image:buffer]",
        "/viewport - data columns: [ViewportBlueprint:",
    ):
        assert expected in text, expected


def test_export_of_a_run_merges_its_episodes(tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    proc = _cli("export-rrd", str(POUR), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "2 episode(s), 202 steps" in proc.stdout
    _verify(out)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["recordings/nope", "-o", "x.rrd"], "no such"),
        (["recordings/pour", "-o", "x.txt"], "must end in .rrd"),
        (["recordings/pour", "--episode", "9", "-o", "x.rrd"], "no finished episode"),
    ],
)
def test_bad_export_input_is_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    args = [a if not a.startswith("x.") else str(tmp_path / a) for a in args]
    proc = _cli("export-rrd", *args)
    assert proc.returncode != 0
    assert message in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr


def test_sink_implements_the_protocol_and_writes_columns(tmp_path: Path) -> None:
    info, scene = make_info(size=16, cameras=("front", "top")), make_scene()
    out = tmp_path / "synthetic.rrd"
    sink = RerunSink(info, scene, mode="save", path=out, flush_every=7)
    assert isinstance(sink, Sink)
    with sink:
        for step, poses, frames in make_records(info, scene, 30):
            sink.write_step(step, poses, frames)
        sink.finish(EpisodeSummary(success=True, reward=1.0, length=30, terminated=True))
        with pytest.raises(WriterStateError):
            sink.write_step(step, poses, frames)
    sink.close()
    _verify(out)
    text = _contents(out)
    assert "/world/bodies/link0 - data columns: [Transform3D:" in text
    assert "/world/cameras/top/rgb - data columns: [Image:buffer]" in text
    # 30 steps flushed every 7 -> columns of 7, 7, 7, 7, 2 rows, not 30 single rows
    assert text.count("rows") < 400 and " with 7 rows" in text
    with pytest.raises(ValueError, match="needs a path"):
        RerunSink(info, scene, mode="save")
