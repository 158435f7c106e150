"""Writers never follow links inside their folders, refuse manifest names that leave them, and
name (and remove) what they failed to write."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from recorder.errors import ManifestError, RunDirError
from recorder.mcap_sink import EpisodeWriter, partial_path
from recorder.run import MANIFEST_NAME, RunWriter, read_manifest
from recorder.training_run import TrainingRunWriter
from tests.fakes.episodes import make_info, make_scene, summary_for, write_episode
from tests.faults import REPO_ROOT


@pytest.fixture()
def victim(tmp_path: Path) -> Path:
    """A file outside every run folder that no writer may touch."""
    path = tmp_path / "elsewhere" / "victim.txt"
    path.parent.mkdir()
    path.write_text("not yours")
    return path


def test_a_planted_partial_link_is_replaced_not_written_through(tmp_path: Path, victim: Path) -> None:
    run = RunWriter(tmp_path / "run", {"task": "pour"})
    path = run.episode_path(0)
    partial_path(path).symlink_to(victim)
    write_episode(path, 3)
    run.add_episode(0, summary_for(3), seed=0)
    assert victim.read_text() == "not yours"
    assert path.is_file() and not path.is_symlink() and not partial_path(path).exists()
    partial_path(run.episode_path(1)).symlink_to(victim)
    write_episode(run.episode_path(1), 2, finish=False)
    assert not partial_path(run.episode_path(1)).is_symlink() and victim.read_text() == "not yours"


def test_an_episode_that_is_a_link_is_foreign(tmp_path: Path) -> None:
    from analysis.check import check_run  # noqa: PLC0415
    from pipelines.errors import PipelineError  # noqa: PLC0415
    from pipelines.jobs import adopt_unlisted  # noqa: PLC0415

    outside = tmp_path / "outside.mcap"
    write_episode(outside, 2)
    run = RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2})
    link = tmp_path / "run" / "episode_0000.mcap"
    link.symlink_to(outside)
    with pytest.raises(RunDirError, match="symbolic link"):
        run.episode_path(0)
    with pytest.raises(RunDirError, match="already exists"):
        EpisodeWriter(link, make_info(), make_scene())
    with pytest.raises(PipelineError, match="symbolic link, not an episode of this run"):
        adopt_unlisted(run)
    problems = check_run(tmp_path / "run")
    assert any("symbolic link" in p for p in problems[link])
    del run  # its lock with it
    manifest = read_manifest(tmp_path / "run")
    manifest["episodes"] = [{"index": 0, "file": "episode_0000.mcap", "seed": 0}]
    (tmp_path / "run" / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(RunDirError, match="symbolic link") as err:
        RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2}, resume=True)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name", ["{outside}", "../outside.mcap", "sub/../../outside.mcap"])
def test_manifest_names_that_leave_the_folder_are_refused(tmp_path: Path, name: str) -> None:
    outside = tmp_path / "outside.mcap"
    write_episode(outside, 2)
    RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2})  # dropped: its lock with it
    manifest = read_manifest(tmp_path / "run")
    manifest["episodes"] = [{"index": 0, "file": name.format(outside=outside), "seed": 0}]
    (tmp_path / "run" / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(ManifestError, match="inside the folder|out of the folder"):
        read_manifest(tmp_path / "run")
    with pytest.raises(ManifestError):  # an absolute name made a resume skip episode 0
        RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2}, resume=True)


def test_a_listed_episode_under_another_name_is_refused(tmp_path: Path) -> None:
    RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2})  # dropped: its lock with it
    (tmp_path / "run" / "sub").mkdir()
    write_episode(tmp_path / "run" / "sub" / "episode_0000.mcap", 2)
    manifest = read_manifest(tmp_path / "run")
    manifest["episodes"] = [{"index": 0, "file": "sub/episode_0000.mcap", "seed": 0}]
    (tmp_path / "run" / MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(RunDirError, match="not episode_0000.mcap"):
        RunWriter(tmp_path / "run", {"task": "pour", "episodes": 2}, resume=True)


def test_inside_accepts_only_relative_names_in_the_folder(tmp_path: Path) -> None:
    from recorder.safe_files import inside  # noqa: PLC0415

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "out").symlink_to(tmp_path.parent)
    assert inside(tmp_path, "a/b.mcap") == tmp_path / "a" / "b.mcap"
    for bad in ("", "/etc/passwd", "..", "a/../../x", "a/out/x"):
        with pytest.raises(ValueError, match="not a relative path|out of the folder"):
            inside(tmp_path, bad)


def test_temporary_files_of_every_writer_never_follow_links(tmp_path: Path, victim: Path) -> None:
    from analysis.output_files import replace_files, replace_folder  # noqa: PLC0415
    from recorder.safe_files import write_atomic  # noqa: PLC0415

    pid = os.getpid()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / f".{MANIFEST_NAME}.{pid}.tmp").symlink_to(victim)
    RunWriter(run_dir, {"task": "pour"}, overwrite=True)
    assert read_manifest(run_dir)["config"] == {"task": "pour"} and not (run_dir / MANIFEST_NAME).is_symlink()

    log = tmp_path / "m.train.mcap"
    log.with_name(log.name + ".partial").symlink_to(victim)
    with TrainingRunWriter(log, {"model": "vae"}) as w:
        w.log(1, {"train/loss": 1.0})
        w.finish()

    (tmp_path / f".results.json.{pid}.tmp").symlink_to(victim)
    replace_files(tmp_path, {"results.json": "{}"})
    target_dir = tmp_path / "elsewhere" / "dir"
    target_dir.mkdir()
    (tmp_path / f".rep.new-{pid}").symlink_to(target_dir, target_is_directory=True)
    replace_folder(tmp_path / "rep", {"metrics.json": "{}"})
    (tmp_path / "final.txt").symlink_to(victim)
    write_atomic(tmp_path / "final.txt", "mine")  # a link at the final name is replaced, not followed

    assert victim.read_text() == "not yours" and list(target_dir.iterdir()) == []
    assert (tmp_path / "final.txt").read_text() == "mine" and not (tmp_path / "final.txt").is_symlink()
    assert json.loads((tmp_path / "results.json").read_text()) == {}
    assert (tmp_path / "rep" / "metrics.json").is_file() and log.is_file()


def test_an_experiment_layout_that_leaves_its_folder_is_refused(tmp_path: Path) -> None:
    from analysis.studies.manifest import BCPourLayout  # noqa: PLC0415
    from pipelines.experiments.common import ExperimentDir, ExperimentDirError  # noqa: PLC0415

    exp = ExperimentDir(tmp_path / "exp", "bc-pour", {"demos": 2})
    exp.set_layout(BCPourLayout.build(["slots"], sizes={"slots": 8}, ablations=(), agents=1))
    manifest_path = exp.manifest_path
    del exp  # its lock with it
    doc = json.loads(manifest_path.read_text())
    for bad in ("/etc", "../elsewhere"):
        doc["layout"]["demos"] = bad
        manifest_path.write_text(json.dumps(doc))
        with pytest.raises(ExperimentDirError, match="layout path") as err:
            ExperimentDir(tmp_path / "exp", "bc-pour", {"demos": 2})
        assert "\n" not in str(err.value)


_FULL_DISK = """
import json, resource, signal, sys
from pathlib import Path
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
from recorder.training_run import TrainingRunWriter
from tests.fakes.episodes import write_episode
out = Path(sys.argv[1])
try:
    if sys.argv[3] == "train":
        with TrainingRunWriter(out, {"model": "vae"}) as w:
            for e in range(100000):
                w.log(e, {"train/loss": float(e)})
    else:
        write_episode(out, 400, size=48, background=sys.argv[3] == "background")
except OSError as err:
    print(json.dumps({"errno": err.errno, "filename": err.filename}))
"""


@pytest.mark.parametrize(("what", "limit"), [("episode", 30_000), ("background", 30_000), ("train", 0),
                                             ("train", 20_000)])
def test_a_full_disk_names_the_file_and_leaves_nothing_half_written(tmp_path: Path, what: str, limit: int) -> None:
    out = tmp_path / ("m.train.mcap" if what == "train" else "episode_0000.mcap")
    proc = subprocess.run([sys.executable, "-c", _FULL_DISK, str(out), str(limit), what], capture_output=True,
                          text=True, timeout=300, cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    error = json.loads(proc.stdout)
    assert error["errno"] == 27 and error["filename"] == str(out) + ".partial"  # EFBIG, named
    assert os.listdir(tmp_path) == [], "the unfinished file is removed"
