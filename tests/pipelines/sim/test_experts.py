"""The scripted experts actually solve their tasks (a seed or two each; rates are in bench/)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.sim.config import default_config
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.pour import N_SPHERES
from pipelines.sim.task import CHUNK


def _run(env: PandaTaskEnv, seed: int) -> tuple[float, float, dict]:
    obs, info = env.reset(seed=seed)
    start = info["reward"]
    expert = env.expert()
    truncated = False
    i = 0
    while not truncated:
        out = expert.act(env.physics, i)
        assert out.chunk.shape == (CHUNK, 7)
        np.testing.assert_array_equal(out.action[:7], out.chunk[0])
        obs, reward, _, truncated, info = env.step(out.action)
        i += 1
    return start, reward, info


def test_pour_expert_pours_real_spheres() -> None:
    env = PandaTaskEnv(
        default_config("pour", resolution=16, cameras=("top",), depth=False, segmentation=False)
    )
    start, reward, info = _run(env, seed=11)
    assert start == 0.0
    assert info["success"] and reward >= 75.0
    terms = info["reward_terms"]
    assert (
        terms["spheres_in_target"] + terms["spheres_in_held_cup"] + terms["spheres_spilled"]
        == N_SPHERES
    )
    env.close()


@pytest.mark.parametrize("n_objects", [1, 3])
def test_push_expert_improves_the_score(n_objects: int) -> None:
    env = PandaTaskEnv(
        default_config(
            "push",
            n_objects=n_objects,
            resolution=16,
            cameras=("top",),
            depth=False,
            segmentation=False,
        )
    )
    start, reward, info = _run(env, seed=2)
    assert reward > start + 10.0
    env.close()
