"""`rolldeck export-rrd` and the Rerun sink: the files pass `rerun rrd verify`."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import POUR, PUSH3, REPO_ROOT

from analysis.replay import open_episode
from recorder.errors import WriterStateError
from recorder.records import EpisodeSummary
from recorder.rerun_sink import EncodedFrame, RerunSink, depth_mm
from recorder.sink import Sink
from tests.fakes.episodes import make_info, make_records, make_scene
from viewer.meshes import extract_meshes, recorded_meshes

LEGACY = REPO_ROOT / "recordings" / "legacy" / "v1_pour_perception" / "episode_0000.mcap"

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


def _columns(path: Path, entity: str, column: str) -> dict[int, object]:
    """{step: value} of one component column of an .rrd, read back with rerun's reader."""
    from rerun.chunk import RrdReader

    values: dict[int, object] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and column in batch.schema.names and not chunk.is_static:
            for step, value in zip(
                batch["step"].to_pylist(), batch[column].to_pylist(), strict=True
            ):
                values[step] = value
    return values


def test_rgb_goes_as_the_recorded_jpeg_bytes(tmp_path: Path) -> None:
    out = tmp_path / "push.rrd"
    proc = _cli("export-rrd", str(PUSH3 / "episode_0000.mcap"), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    _verify(out)
    text = _contents(out)
    assert "/world/cameras/front/rgb - data columns: [EncodedImage:blob]" in text
    assert "/world/cameras/front/rgb - data columns: [EncodedImage:media_type]" in text
    assert "Image:buffer" not in text.split("/world/cameras/front/rgb")[1].split("\n")[0]
    with open_episode(PUSH3 / "episode_0000.mcap") as ep:
        for cam in ("front", "top"):
            blobs = _columns(out, f"/world/cameras/{cam}/rgb", "EncodedImage:blob")
            assert sorted(blobs) == list(range(ep.num_steps))
            for step in (0, 140, ep.num_steps - 1):
                fmt, data = ep.encoded_rgb(cam, step=step)
                assert fmt == "jpeg" and bytes(blobs[step][0]) == data  # type: ignore[index]
            depth = _columns(out, f"/world/cameras/{cam}/depth", "DepthImage:buffer")
            frame = ep.frame(cam, step=140)
            assert frame.depth is not None
            sent = np.frombuffer(bytes(depth[140][0]), "<u2")  # type: ignore[index]
            assert np.array_equal(sent, depth_mm(frame.depth).ravel())
            assert np.abs(sent / 1000.0 - frame.depth.ravel()).max() <= 0.0005 + 1e-6  # rounded millimetres


def test_an_episode_recorded_with_frame_every_exports_its_frames_on_their_steps(tmp_path: Path) -> None:
    run = tmp_path / "sparse"
    proc = _cli("record", "--task", "push", "--objects", "1", "--resolution", "32", "--camera", "top",
                "--seconds", "1.2", "--frame-every", "5", "--out", str(run))
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "sparse.rrd"
    proc = _cli("export-rrd", str(run / "episode_0000.mcap"), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    _verify(out)
    with open_episode(run / "episode_0000.mcap") as ep:
        blobs = _columns(out, "/world/cameras/top/rgb", "EncodedImage:blob")
        assert sorted(blobs) == [0, 5, 10, 12]
        assert bytes(blobs[10][0]) == ep.encoded_rgb("top", step=10)[1]  # type: ignore[index]
        assert sorted(_columns(out, "/world/cameras/top/segmentation", "SegmentationImage:buffer")) == [0, 5, 10, 12]
        assert len(_columns(out, "/reward", "Scalars:scalars")) == ep.num_steps == 13


def test_an_export_loads_neither_torch_nor_the_sim_nor_mujoco(tmp_path: Path) -> None:
    code = (
        "import sys; from pipelines.cli import main; "
        f"assert main(['export-rrd', {str(PUSH3 / 'episode_0000.mcap')!r}, '-o', {str(tmp_path / 'e.rrd')!r}]) == 0; "
        "print(sorted(m for m in ('torch', 'pipelines.sim', 'mujoco', 'trimesh', 'gymnasium', 'pandas') "
        "if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=REPO_ROOT, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    _verify(tmp_path / "e.rrd")


def test_meshes_come_from_the_recorded_scene_as_the_mjcf_gives_them() -> None:
    with open_episode(PUSH3 / "episode_0000.mcap") as ep:
        ours = recorded_meshes(ep)
        theirs = extract_meshes(ep.scene).parts
    assert ours is not None and len(ours) == len(theirs) == 14
    for a, b in zip(ours, theirs, strict=True):
        assert a.body == b.body and np.allclose(a.rgba, b.rgba)
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    with open_episode(LEGACY) as ep:
        assert recorded_meshes(ep) is None  # recorded before /scene: the export compiles its MJCF


def test_an_episode_without_a_recorded_scene_still_exports_its_meshes(tmp_path: Path) -> None:
    out = tmp_path / "legacy.rrd"
    proc = _cli("export-rrd", str(LEGACY), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    _verify(out)
    assert "/world/bodies/panda0_link7/mesh_0 - data columns: [Mesh3D:" in _contents(out)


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


def test_sink_passes_encoded_frames_through(tmp_path: Path) -> None:
    info, scene = make_info(size=16, cameras=("front",)), make_scene()
    out = tmp_path / "encoded.rrd"
    records = list(make_records(info, scene, 5))
    with RerunSink(info, scene, mode="save", path=out) as sink:
        for k, (step, poses, frames) in enumerate(records):
            f = frames[0]
            blob = b"\x89PNG fake " + bytes([k])
            sink.write_step(
                step, poses, (EncodedFrame(f.camera, "png", blob, f.depth, f.segmentation),)
            )
        with pytest.raises(ValueError, match="EncodedFrame and CameraFrame in one episode"):
            sink.write_step(step, poses, frames)
    blobs = _columns(out, "/world/cameras/front/rgb", "EncodedImage:blob")
    assert [bytes(blobs[s.index][0]) for s, _, _ in records] == [
        b"\x89PNG fake " + bytes([k]) for k in range(5)
    ]  # type: ignore[index]


# -- the output is replaced whole: kills, full disks and read-only folders leave the old one ------


def _leftovers(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if n.startswith((".", "rolldeck-rrd-")))


def _kill_when_writing(source: Path, out: Path, attempts: int = 10) -> int:
    """Starts exports of `source` over `out` and SIGKILLs one as soon as it writes anything
    beside or over `out`; returns how many were killed mid-write (the others finished)."""
    from tests.faults import start  # noqa: PLC0415

    killed = 0
    for _ in range(attempts):
        before = out.stat()
        proc = start("export-rrd", source, "-o", out)
        while proc.poll() is None:
            now = out.stat()
            if _leftovers(out.parent) or (now.st_ino, now.st_size, now.st_mtime_ns) != (
                    before.st_ino, before.st_size, before.st_mtime_ns):
                proc.send_signal(signal.SIGKILL)
                break
        killed += proc.wait() == -signal.SIGKILL
        if killed:
            return killed
    return killed


@pytest.mark.parametrize("source", [PUSH3 / "episode_0000.mcap", POUR], ids=["episode", "run"])
def test_a_killed_export_leaves_the_previous_file_whole_and_its_litter_is_swept(
        tmp_path: Path, source: Path) -> None:
    out = tmp_path / "x.rrd"
    assert _cli("export-rrd", str(source), "-o", str(out)).returncode == 0
    good = out.read_bytes()
    assert _kill_when_writing(source, out) >= 1, "no export was caught mid-write"
    assert out.read_bytes() == good, "the previous export is intact"
    _verify(out)
    again = _cli("export-rrd", str(source), "-o", str(out))
    assert again.returncode == 0, again.stderr
    _verify(out)
    assert _leftovers(tmp_path) == [], "what the killed export left is swept by the next one"


@pytest.mark.parametrize("source", [PUSH3 / "episode_0000.mcap", POUR], ids=["episode", "run"])
def test_a_full_disk_is_one_line_and_keeps_the_previous_export(tmp_path: Path, source: Path) -> None:
    from tests.faults import one_line, rolldeck  # noqa: PLC0415

    out = tmp_path / "x.rrd"
    assert _cli("export-rrd", str(source), "-o", str(out)).returncode == 0
    good = out.read_bytes()
    proc = rolldeck("export-rrd", source, "-o", out, fsize=200_000)
    assert proc.returncode == 1, proc.stderr
    line = one_line(proc.stderr)
    assert str(tmp_path) in line and ("File too large" in line or "merge failed" in line), line
    assert out.read_bytes() == good and _leftovers(tmp_path) == []


def test_a_read_only_folder_is_one_line_and_keeps_the_previous_export(tmp_path: Path) -> None:
    from tests.faults import one_line, rolldeck_read_only  # noqa: PLC0415

    out = tmp_path / "x.rrd"
    assert _cli("export-rrd", str(PUSH3 / "episode_0000.mcap"), "-o", str(out)).returncode == 0
    good = out.read_bytes()
    proc = rolldeck_read_only(tmp_path, "export-rrd", PUSH3 / "episode_0000.mcap", "-o", out)
    assert proc.returncode == 1, proc.stderr
    assert str(tmp_path) in one_line(proc.stderr)
    assert out.read_bytes() == good and _leftovers(tmp_path) == []


def test_an_export_over_a_link_replaces_the_link_not_its_target(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("not yours")
    (tmp_path / "x.rrd").symlink_to(victim)
    assert _cli("export-rrd", str(PUSH3 / "episode_0000.mcap"), "-o", str(tmp_path / "x.rrd")).returncode == 0
    assert victim.read_text() == "not yours" and not (tmp_path / "x.rrd").is_symlink()
    _verify(tmp_path / "x.rrd")
