"""Re-simulating a committed fixture's seed and config reproduces the recorded trajectory.

A change to the sim, the tasks or the experts that alters behaviour fails here; if it is
intended, regenerate the fixtures (`make fixtures`). The tolerance follows the fixture's
provenance (`pipelines.resim`): exact with the versions that recorded it, the documented
cross-version tolerance (with a notice) otherwise.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from pipelines import resim, rollout
from pipelines.sim.config import TaskConfig
from pipelines.sim.env import PandaTaskEnv

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"


@pytest.mark.parametrize("run", ["push_1obj", "push_3obj", "pour"])
def test_resimulation_matches_fixture(run: str) -> None:
    result = resim.resimulate(RECORDINGS / run / "episode_0000.mcap")
    if result.differences:
        print(result.notice())
    else:
        assert result.tolerance == resim.SAME_VERSIONS
    assert result.ok, result


def test_cross_version_recordings_get_a_notice_and_the_documented_tolerance(
    tmp_path: Path,
) -> None:
    # the schema 1 fixture (mujoco 4.0.1) has no provenance: every version reads "unknown"
    legacy = RECORDINGS / "legacy" / "v1_pour_perception"
    run = tmp_path / "v1"
    run.mkdir()
    for name in ("episode_0000.mcap", "run.json"):
        (run / name).write_bytes((legacy / name).read_bytes())
    result = resim.resimulate(run / "episode_0000.mcap")
    assert result.tolerance == resim.CROSS_VERSIONS
    assert "mujoco unknown -> " in result.notice() and "cross-version tolerance" in result.notice()
    assert result.ok, result


def test_a_rollout_is_the_same_recorded_or_not(tmp_path: Path) -> None:
    """Recording used to refresh body poses after reset (camera_infos), which the push
    expert reads: the recorded push_3obj trajectory differed by 0.59 rad from an
    unrecorded rollout of the same seed."""
    config = json.loads((RECORDINGS / "push_3obj" / "run.json").read_text())["config"]
    config = dataclasses.replace(TaskConfig.from_dict(config["task_config"]), episode_seconds=8.0)
    runs = []
    for path in (None, tmp_path / "episode_0000.mcap"):
        env = PandaTaskEnv(config)
        steps: list = []
        rollout.run_episode(env, seed=5, path=path, on_step=steps.append)
        env.close()
        runs.append([s.joint_pos.tolist() for s in steps])
    assert runs[0] == runs[1]
