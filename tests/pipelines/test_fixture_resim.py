"""Re-simulating a committed fixture's seed and flags reproduces the recorded trajectory.

A change to the sim, the tasks or the experts that alters behaviour fails here; if it is
intended, regenerate the fixtures (`python recordings/regenerate.py --force`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from analysis.replay import open_episode
from pipelines import record, rollout
from pipelines.sim.env import PandaTaskEnv

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
EXPECTED = json.loads((RECORDINGS / "expected.json").read_text())


def _config(flags: list[str]):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    record.register(sub)
    args = parser.parse_args(["record", *flags, "--out", "unused"])
    return record.config_from_args(args)


@pytest.mark.parametrize("run", ["push_1obj", "pour"])
def test_resimulation_matches_fixture(run: str, tmp_path: Path) -> None:
    config = _config(EXPECTED[f"{run}/"]["flags"])
    env = PandaTaskEnv(config)
    recorded = open_episode(RECORDINGS / run / "episode_0000.mcap")
    steps: list = []
    result = rollout.run_episode(env, seed=recorded.info.seed, on_step=steps.append)
    env.close()
    assert result.summary.length == recorded.summary.length
    assert result.summary.reward == pytest.approx(recorded.summary.reward, abs=1e-6)
    for ours, theirs in zip(steps, recorded.steps(), strict=True):
        np.testing.assert_allclose(ours.joint_pos, theirs.joint_pos, atol=1e-6)
        assert ours.events == theirs.events
    recorded.close()
