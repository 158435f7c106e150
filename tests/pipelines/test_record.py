"""`rolldeck record` end to end: real sim, real MCAP files, read back through replay."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.replay import open_episode, open_run

CHEAP = ["--resolution", "32", "--camera", "top", "--seconds", "1.0"]


def _rolldeck(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_record_writes_a_replayable_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _rolldeck(
        "record", "--task", "pour", "--episodes", "2", "--out", str(out), "--seed", "4", *CHEAP
    )
    assert proc.returncode == 0, proc.stderr
    assert "episode 0001 seed 5" in proc.stderr
    run = open_run(out)
    assert len(run.episode_paths) == 2 and not run.incomplete_paths
    manifest = json.loads((out / "run.json").read_text())
    assert [e["seed"] for e in manifest["episodes"]] == [4, 5]
    with open_episode(run.episode_paths[0]) as ep:
        assert ep.info.task == "pour" and ep.info.seed == 4
        assert ep.num_steps == 11 and ep.summary is not None and ep.summary.length == 11
        frame = ep.frame("top", step=5)
        assert frame.rgb.shape == (32, 32, 3) and frame.segmentation is not None
        steps = list(ep.steps())
        assert [s.index for s in steps] == list(range(11))
        assert np.all(np.diff([s.sim_time_ns for s in steps]) == 100_000_000)
        assert steps[3].action_chunk is not None and steps[3].action_chunk.shape == (10, 7)
        names = {o.name for o in ep.info.objects}
        assert {"held_cup", "target_cup", "sphere_00", "sphere_11"} <= names
        assert "scene.xml" in ep.scene.mjcf_xml or ep.scene.mjcf_xml.startswith("<mujoco")


def test_record_with_workers_matches_serial(tmp_path: Path) -> None:
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    args = ["record", "--task", "push", "--objects", "1", "--episodes", "2", *CHEAP]
    assert _rolldeck(*args, "--out", str(serial)).returncode == 0
    proc = _rolldeck(*args, "--out", str(parallel), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    for name in ("episode_0000.mcap", "episode_0001.mcap"):
        with open_episode(serial / name) as a, open_episode(parallel / name) as b:
            assert a.summary == b.summary
            np.testing.assert_array_equal(a.step(10).joint_pos, b.step(10).joint_pos)


def test_frame_every_keeps_every_kth_frame_and_the_last_with_the_same_states(tmp_path: Path) -> None:
    every, sparse = tmp_path / "every", tmp_path / "sparse"
    args = ["record", "--task", "push", "--objects", "1", "--episodes", "1", "--encoder", "slots",
            "--encoder-camera", "top", "--resolution", "32", "--camera", "top", "--seconds", "1.2"]
    assert _rolldeck(*args, "--out", str(every)).returncode == 0
    proc = _rolldeck(*args, "--out", str(sparse), "--frame-every", "5")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((sparse / "run.json").read_text())["config"]["frame_every"] == 5
    with open_episode(every / "episode_0000.mcap") as a, open_episode(sparse / "episode_0000.mcap") as b:
        assert a.num_steps == b.num_steps == 13 and a.summary == b.summary
        assert a.frame_every == 1 and b.frame_every == 5
        assert list(b.frame_steps()) == [0, 5, 10, 12]
        topics = b.topics()
        for stream in ("rgb", "depth", "segmentation", "calibration"):
            assert topics[f"/camera/top/{stream}"].count == 4
        assert len(list(b.iter_slots())) == 4
        times = b.step_times()
        assert [t for t, _ in b.iter_slots()] == [int(times[i]) for i in (0, 5, 10, 12)]
        for i in (0, 5, 10, 12):  # the kept frames are the frames of those steps
            np.testing.assert_array_equal(a.frame("top", step=i).segmentation, b.frame("top", step=i).segmentation)
        np.testing.assert_array_equal(b.frame("top", step=9).rgb, b.frame("top", step=5).rgb)  # latest kept
        np.testing.assert_array_equal(a.step(11).joint_pos, b.step(11).joint_pos)
    check = _rolldeck("check", str(sparse))
    assert check.returncode == 0, check.stdout + check.stderr


def test_killed_run_keeps_finished_episodes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pipelines.cli",
            "record",
            "--task",
            "pour",
            "--episodes",
            "5",
            "--out",
            str(out),
            "--resolution",
            "32",
            "--camera",
            "top",
            "--seconds",
            "3",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 240
    while time.time() < deadline:
        if (out / "episode_0001.mcap.partial").exists() and (out / "episode_0000.mcap").exists():
            break
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    run = open_run(out)
    assert out / "episode_0000.mcap" in run.episode_paths
    assert run.incomplete_paths, "the killed episode must stay recognisably incomplete"
    with open_episode(out / "episode_0000.mcap") as ep:
        assert ep.complete and ep.summary is not None
    info = _rolldeck("info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    assert "partial" in info.stdout
    check = _rolldeck("check", str(out))
    assert check.returncode == 1 and "incomplete" in (check.stdout + check.stderr).lower()

    first = (out / "episode_0000.mcap").read_bytes()
    manifest = (out / "run.json").read_bytes()
    other = _rolldeck("record", "--task", "pour", "--episodes", "5", "--out", str(out), "--resolution", "48",
                      "--camera", "top", "--seconds", "3")  # fmt: skip
    assert other.returncode == 1 and "different config" in other.stderr and "48" in other.stderr
    assert len(other.stderr.strip().splitlines()) == 1 and "Traceback" not in other.stderr
    assert (out / "run.json").read_bytes() == manifest, "a refused resume must not touch the manifest"

    again = _rolldeck("record", "--task", "pour", "--episodes", "5", "--out", str(out), "--resolution", "32",
                      "--camera", "top", "--seconds", "3")  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert "resuming" in again.stderr and "episode 0000" not in again.stderr
    run = open_run(out)
    assert [p.name for p in run.episode_paths] == [f"episode_{i:04d}.mcap" for i in range(5)]
    assert not run.incomplete_paths and (out / "episode_0000.mcap").read_bytes() == first
    assert [e["seed"] for e in json.loads((out / "run.json").read_text())["episodes"]] == [0, 1, 2, 3, 4]
    assert _rolldeck("check", str(out)).returncode == 0


@pytest.mark.parametrize(
    "flags, fragment, code",
    [
        (["--task", "stack"], "invalid choice", 2),
        (["--task", "pour", "--episodes", "0"], "positive integer", 2),
        (["--task", "push", "--objects", "4"], "n_objects=4", 2),
        (["--task", "pour", "--split", "ood"], "applies to pour-hard and act only", 2),
        (["--task", "pour", "--resolution", "0"], "resolution", 2),
        (["--task", "pour", "--camera", "side"], "invalid choice", 2),
        (["--task", "pour", "--bogus"], "unrecognized arguments", 2),
    ],
)
def test_bad_flags_are_one_line(tmp_path: Path, flags: list[str], fragment: str, code: int) -> None:
    proc = _rolldeck("record", *flags, "--out", str(tmp_path / "x"))
    assert proc.returncode == code
    assert fragment in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_refuses_a_used_run_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = _rolldeck("record", "--task", "pour", "--out", str(out), *CHEAP)
    assert proc.returncode == 1
    assert len(proc.stderr.strip().splitlines()) == 1 and "not empty" in proc.stderr
    assert (out / "notes.txt").read_text() == "mine"


def test_record_also_saves_rerun_files(tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "run"
    proc = _rolldeck("record", "--task", "push", "--objects", "1", "--out", str(out), *CHEAP,
                     "--rerun", "save")
    assert proc.returncode == 0, proc.stderr
    rrd = out / "episode_0000.rrd"
    assert rrd.is_file() and rrd.stat().st_size > 0
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    verify = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True,
                            timeout=120, env={**os.environ, "RERUN_ANALYTICS": "off"})
    assert verify.returncode == 0, verify.stderr
    bad = _rolldeck("record", "--task", "pour", "--out", str(tmp_path / "x"), *CHEAP,
                    "--rerun", "spawn", "--workers", "2")
    assert bad.returncode == 2 and "--workers 1" in bad.stderr


def test_a_resume_adopts_finished_files_the_manifest_missed(tmp_path: Path) -> None:
    from pipelines.jobs import resume_jobs  # noqa: PLC0415
    from recorder.mcap_sink import partial_path  # noqa: PLC0415
    from recorder.run import RunWriter, read_manifest  # noqa: PLC0415
    from tests.fakes.episodes import write_episode  # noqa: PLC0415

    run = RunWriter(tmp_path / "run", {"task": "pour", "episodes": 3, "seed": 100})
    write_episode(run.episode_path(0), 2, seed=100, episode_index=0)  # killed before add_episode
    write_episode(run.episode_path(1), 2, seed=101, episode_index=1, finish=False)  # killed mid-episode
    assert partial_path(run.episode_path(1)).exists()
    resumed = RunWriter(tmp_path / "run", {"task": "pour", "episodes": 3, "seed": 100}, resume=True)
    jobs = resume_jobs(resumed, 3, 100, "expert")
    assert [(j.index, j.seed) for j in jobs] == [(1, 101), (2, 102)]
    assert [(e["index"], e["seed"]) for e in read_manifest(tmp_path / "run")["episodes"]] == [(0, 100)]


# -- one writer per folder, workers that die with their parent, full and read-only disks ----------

SLOW = ["--task", "pour", "--resolution", "32", "--camera", "top", "--seconds", "3"]


def test_a_second_record_of_the_same_folder_is_refused_naming_the_first(tmp_path: Path) -> None:
    from tests.faults import one_line, rolldeck, start, wait_for  # noqa: PLC0415

    out = tmp_path / "run"
    first = start("record", *SLOW, "--episodes", "3", "--out", out)
    try:
        assert wait_for(lambda: (out / "episode_0000.mcap.partial").exists(), 240, alive=first), "never started"
        second = rolldeck("record", *SLOW, "--episodes", "3", "--out", out)
        assert second.returncode == 1
        line = one_line(second.stderr)
        assert f"pid {first.pid}" in line and str(out) in line and "in use" in line
        assert first.wait(timeout=300) == 0, first.stderr.read() if first.stderr else ""
    finally:
        first.kill()
        first.wait()
    manifest = json.loads((out / "run.json").read_text())
    assert [e["index"] for e in manifest["episodes"]] == [0, 1, 2]
    assert sorted(p.name for p in out.iterdir()) == ["episode_0000.mcap", "episode_0001.mcap",
                                                      "episode_0002.mcap", "run.json"]
    assert _rolldeck("check", str(out)).returncode == 0


def test_workers_die_with_a_killed_parent_and_the_resume_is_consistent(tmp_path: Path) -> None:
    import psutil  # noqa: PLC0415

    from tests.faults import gone_within, rolldeck, start, wait_for  # noqa: PLC0415

    out = tmp_path / "run"
    args = ["record", *SLOW, "--episodes", "6", "--workers", "2", "--out", out]
    parent = start(*args)
    try:
        me = psutil.Process(parent.pid)

        def workers() -> list[psutil.Process]:
            try:
                kids = me.children(recursive=True)
                return [k for k in kids if k.cmdline()[:3] == me.cmdline()[:3]]  # forked, not the tracker
            except psutil.Error:
                return []

        def recording() -> bool:
            return len(workers()) >= 2 and any(out.glob("*.mcap.partial"))

        assert wait_for(recording, 240, every=0.1, alive=parent), "workers never started an episode"
        pool = [w.pid for w in workers()]
        os.kill(parent.pid, signal.SIGKILL)
        lived = gone_within(pool, 5.0)
        parent.wait()
        assert lived is not None, f"workers {pool} outlived their parent by more than 5 s"
        print(f"{len(pool)} workers gone {lived * 1000:.0f} ms after the parent's SIGKILL")
    finally:
        parent.kill()
        parent.wait()
    listed = {e["file"] for e in json.loads((out / "run.json").read_text())["episodes"]}
    finished = {p.name for p in out.glob("*.mcap")}
    time.sleep(1.0)  # a surviving worker would finish an episode the manifest does not list
    assert {p.name for p in out.glob("*.mcap")} == finished
    assert finished - listed <= {f"episode_{i:04d}.mcap" for i in range(6)}
    again = rolldeck(*args)
    assert again.returncode == 0, again.stderr
    manifest = json.loads((out / "run.json").read_text())
    assert [e["index"] for e in manifest["episodes"]] == list(range(6))
    assert [e["seed"] for e in manifest["episodes"]] == list(range(6))
    assert not list(out.glob("*.partial")) and not list(out.glob(".*"))
    check = rolldeck("check", out)
    assert check.returncode == 0, check.stdout + check.stderr


def test_a_full_disk_is_one_line_naming_the_file_and_leaves_no_half_episode(tmp_path: Path) -> None:
    from tests.faults import one_line, rolldeck  # noqa: PLC0415

    out = tmp_path / "run"
    proc = rolldeck("record", "--task", "pour", "--out", out, *CHEAP, fsize=20_000)
    assert proc.returncode == 1
    line = one_line(proc.stderr, progress=True)
    assert f"{out / 'episode_0000.mcap.partial'}: File too large" in line
    assert sorted(p.name for p in out.iterdir()) == ["run.json"], "no half-written episode, no lock left"
    assert json.loads((out / "run.json").read_text())["episodes"] == []


def test_a_read_only_folder_is_one_line_naming_the_file(tmp_path: Path) -> None:
    from tests.faults import one_line, read_only_method, rolldeck_read_only  # noqa: PLC0415

    out = tmp_path / "run"
    out.mkdir()
    proc = rolldeck_read_only(out, "record", "--task", "pour", "--out", out, *CHEAP)
    assert proc.returncode == 1, proc.stderr
    line = one_line(proc.stderr)
    reason = {"bind-mount": "Read-only file system", "chmod": "Permission denied", "fsize=0": "File too large"}
    assert str(out) in line and reason[read_only_method()] in line, line
    assert list(out.iterdir()) == []
