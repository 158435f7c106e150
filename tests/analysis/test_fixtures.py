"""Every fixture ever committed under recordings/ keeps replaying, with its expected outcome."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.replay import open_episode, open_run
from recorder.records import FIRST_OBJECT_ID, ROBOT_ID

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
EXPECTED = json.loads((RECORDINGS / "expected.json").read_text())
ALL_FIXTURES = sorted(RECORDINGS.rglob("*.mcap"))


def test_there_are_fixtures_of_every_recorded_task() -> None:
    tasks = set()
    for path in ALL_FIXTURES:
        with open_episode(path) as ep:
            tasks.add(ep.info.task)
    assert tasks == {"pour", "push", "act"}


@pytest.mark.parametrize("path", ALL_FIXTURES, ids=lambda p: str(p.relative_to(RECORDINGS)))
def test_fixture_replays(path: Path) -> None:
    with open_episode(path) as ep:
        assert ep.complete and ep.summary is not None
        key = str(path.relative_to(RECORDINGS))
        if key in EXPECTED:  # current fixtures; legacy ones only need to replay
            want = EXPECTED[key]
            assert ep.info.seed == want["seed"]
            assert ep.summary.success == want["success"]
            assert ep.summary.reward == pytest.approx(want["reward"])
            assert ep.summary.length == want["length"] == ep.num_steps
        steps = list(ep.steps())
        assert steps[-1].reward == pytest.approx(ep.summary.reward)
        seen: set[int] = set()
        for cam in ep.info.cameras:
            for step in (0, ep.num_steps // 2, ep.num_steps - 1):
                frame = ep.frame(cam.name, step=step)
                assert frame.rgb.shape == (cam.height, cam.width, 3)
                seen |= set(np.unique(frame.segmentation).tolist())
        assert ROBOT_ID in seen
        assert seen & {o.instance_id for o in ep.info.objects}
        assert min(o.instance_id for o in ep.info.objects) >= FIRST_OBJECT_ID  # a pool lists what it placed
        poses = ep.poses(ep.num_steps - 1)
        assert poses.position.shape == (len(ep.body_names), 3)
        assert "panda0_link7" in ep.body_names
        assert ep.scene.mjcf_xml.startswith("<mujoco")


@pytest.mark.parametrize("run_dir", sorted({p.parent for p in ALL_FIXTURES}), ids=lambda p: p.name)
def test_fixture_runs_pass_check(run_dir: Path) -> None:
    run = open_run(run_dir)
    assert run.manifest is not None and not run.incomplete_paths
    proc = subprocess.run([sys.executable, "-m", "pipelines.cli", "check", str(run_dir)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_fixture_scene_rebuilds_in_mujoco_without_the_code() -> None:
    """The attached MJCF + meshes compile on their own and match the recorded bodies."""
    import mujoco

    with open_episode(RECORDINGS / "pour" / "episode_0000.mcap") as ep:
        model = mujoco.MjModel.from_xml_string(ep.scene.mjcf_xml, ep.scene.assets)
        names = tuple(model.body(i).name for i in range(1, model.nbody))
        assert names == ep.body_names
