"""`rolldeck/PushMacro-v0`: the macro-push environment, its action set and its observations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pipelines.sim  # noqa: F401 (registers the ids)
from pipelines.sim.push_macro import (
    DIRECTIONS,
    GOAL_TOLERANCE,
    LENGTHS,
    PushMacroEnv,
    describe,
    n_actions,
    true_distances,
)


@pytest.fixture(scope="module")
def env() -> PushMacroEnv:
    made = gym.make("rolldeck/PushMacro-v0", n_objects=2, resolution=48)
    yield made.unwrapped  # type: ignore[misc]
    made.close()


def _toward_goal(env: PushMacroEnv, obs: dict) -> int:
    """The action pushing the farthest object straight at its goal (true goals: a test oracle)."""
    goals, c = env.env.task.goals, obs["objects"]
    d = np.linalg.norm(goals - c, axis=1)
    k = int(np.argmax(d))
    angle = np.arctan2(*(goals[k] - c[k])[::-1])
    direction = int(np.round(angle / (2 * np.pi / DIRECTIONS))) % DIRECTIONS
    length = int(np.argmin(np.abs(np.array(LENGTHS) - d[k])))
    return 1 + k * DIRECTIONS * len(LENGTHS) + direction * len(LENGTHS) + length


def test_passes_gymnasium_check_env() -> None:
    small = PushMacroEnv(1, resolution=32, max_pushes=2)
    check_env(small, skip_render_check=True)
    small.close()


def test_actions_decode_to_object_direction_length() -> None:
    assert n_actions(3) == 1 + 3 * DIRECTIONS * len(LENGTHS)
    assert describe(0, 2) is None
    assert describe(1, 2) == (0, 0, 0)
    assert describe(n_actions(2) - 1, 2) == (1, DIRECTIONS - 1, len(LENGTHS) - 1)
    with pytest.raises(ValueError):
        describe(n_actions(2), 2)


def test_observation_shows_every_object_and_the_centroids_match(env: PushMacroEnv) -> None:
    obs, info = env.reset(seed=3)
    assert obs["mask"].sum() > 0 and obs["goal"].sum() > 0
    assert not (env.seg == 2).any()  # the arm is parked out of the top camera's view
    truth = env.env.task.object_positions(env.env.physics)[:, :2]
    assert np.abs(obs["objects"] - truth).max() < 0.015
    assert info["mean_distance"] == pytest.approx(true_distances(env.env).mean())


def test_pushing_toward_the_goal_gets_there_and_rewards_progress(env: PushMacroEnv) -> None:
    obs, info = env.reset(seed=3)
    start, total = info["mean_distance"], 0.0
    for _ in range(env.max_pushes):
        obs, reward, terminated, truncated, info = env.step(_toward_goal(env, obs))
        total += reward
        if truncated or info["success"]:
            break
    assert info["mean_distance"] < start / 2
    assert total == pytest.approx(start - info["mean_distance"])  # the oracle reward telescopes
    assert info["success"] == bool(np.all(info["distances"] <= GOAL_TOLERANCE))


def test_stop_ends_the_episode_without_moving(env: PushMacroEnv) -> None:
    env.reset(seed=4)
    before = env.env.physics.data.qpos.copy()
    _, reward, terminated, truncated, info = env.step(0)
    assert terminated and not truncated and reward == 0.0 and info["pushes"] == 0
    assert np.array_equal(before, env.env.physics.data.qpos)


def test_goal_image_leaves_the_episode_untouched() -> None:
    """Rendering the goal on a scratch copy must not change the rollout."""
    from pipelines.sim.push_macro import goal_segmentation

    a, b = PushMacroEnv(1, resolution=32), PushMacroEnv(1, resolution=32)
    a.reset(seed=7)
    b.reset(seed=7)
    goal_segmentation(b.env)
    for env in (a, b):
        env.step(5)
    assert np.array_equal(a.env.data.qpos, b.env.data.qpos)
    a.close()
    b.close()
