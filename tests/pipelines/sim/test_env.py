"""Conformance tests every registered task goes through (dm_control's suite_test style)."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pipelines.sim.config import TaskConfig, default_config
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.registration import register_envs
from pipelines.sim.task import task_names
from recorder.records import FIRST_OBJECT_ID, ROBOT_ID, TABLE_ID

CHEAP = {"resolution": 32, "cameras": ("top",)}
TASKS = ["pour", "push", "pour-hard", "act"]


def _env(task: str, **kw: object) -> PandaTaskEnv:
    return PandaTaskEnv(default_config(task, **{**CHEAP, **kw}))


def test_tasks_are_registered() -> None:
    assert set(task_names()) == set(TASKS)


@pytest.mark.parametrize("task", TASKS)
def test_check_env_passes(task: str) -> None:
    env = _env(task, episode_seconds=1.0)
    check_env(env, skip_render_check=True)
    env.close()


def test_gymnasium_ids_register_on_import_in_a_fresh_interpreter() -> None:
    code = (
        "import gymnasium, pipelines.sim\n"
        "import pipelines.sim.registration as r; r.register_envs()  # idempotent\n"
        "env = gymnasium.make('rolldeck/Pour-v0', resolution=32, cameras=('front',),"
        " episode_seconds=1.0)\n"
        "obs, _ = env.reset(seed=0)\n"
        "ids = sorted(gymnasium.registry.keys() & {'rolldeck/Pour-v0', 'rolldeck/Push-v0',"
        " 'rolldeck/PourHard-v0'})\n"
        "print(ids, obs['images']['front']['rgb'].shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (
        "['rolldeck/Pour-v0', 'rolldeck/PourHard-v0', 'rolldeck/Push-v0'] (32, 32, 3)"
    )


def test_gymnasium_ids() -> None:
    register_envs()
    env = gym.make("rolldeck/Pour-v0", resolution=32, cameras=("front",), episode_seconds=1.0)
    obs, info = env.reset(seed=3)
    assert obs["images"]["front"]["rgb"].shape == (32, 32, 3)
    assert info["segmentation"]["front"].shape == (32, 32)
    env.close()
    env = gym.make("rolldeck/Push-v0", resolution=32, cameras=("top",), n_objects=1)
    env.reset(seed=0)
    env.close()
    env = gym.make("rolldeck/PourHard-v0", resolution=32, cameras=("top",), split="ood")
    _, info = env.reset(seed=0)
    assert info["task"]["split"] == "ood" and "bowl" in info["task"]["distractor_kinds"]
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_observations_match_spec_and_are_finite(task: str) -> None:
    env = _env(task, cameras=("front", "top"))
    obs, info = env.reset(seed=1)
    expert = env.expert()
    for i in range(3):
        assert env.observation_space.contains(obs)
        for key in ("joint_pos", "joint_vel", "gripper"):
            assert np.all(np.isfinite(obs[key]))
        for cam in ("front", "top"):
            assert np.all(np.isfinite(obs["images"][cam]["depth"]))
            assert info["segmentation"][cam].dtype == np.uint16
        obs, reward, terminated, truncated, info = env.step(expert.act(env.physics, i).action)
        assert np.isfinite(reward)
    env.close()


def _trajectory(task: str, seed: int, steps: int) -> list[np.ndarray]:
    env = _env(task)
    obs, _ = env.reset(seed=seed)
    expert = env.expert()
    states = [env.data.qpos.copy()]
    for i in range(steps):
        out = expert.act(env.physics, i)
        obs, *_ = env.step(out.action)
        states.append(env.data.qpos.copy())
        states.append(obs["images"]["top"]["rgb"].copy())
    env.close()
    return states


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_trajectory_bit_for_bit(task: str) -> None:
    a = _trajectory(task, seed=7, steps=12)
    b = _trajectory(task, seed=7, steps=12)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("task", TASKS)
def test_initial_state_is_randomised(task: str) -> None:
    env = _env(task)
    env.reset(seed=0)
    q0, facts0 = env.physics.joint_pos(), env.task.facts()
    env.reset(seed=1)
    q1, facts1 = env.physics.joint_pos(), env.task.facts()
    assert np.abs(q0 - q1).max() > 1e-3
    assert facts0 != facts1
    env.close()


def test_arrays_do_not_share_memory() -> None:
    env = _env("pour")
    obs, _ = env.reset(seed=0)
    q = obs["joint_pos"]
    q[:] = 99.0
    assert not np.allclose(env.physics.joint_pos(), 99.0)
    env.close()


def _spread_objects_on_table(env: PandaTaskEnv) -> None:
    """Moves every free object of the episode to its own visible spot on the table (for the
    seg test); the parked ones of a pool stay parked."""
    model, data = env.model, env.data
    present = [spec for _, spec in env.task.present_objects(env.scene_xml)]
    free = [o for o in present if model.body(o.name).jntnum[0] > 0]
    for i, spec in enumerate(free):
        joint = model.joint(model.body(spec.name).jntadr[0])
        row, col = divmod(i, 4)
        data.qpos[joint.qposadr[0] : joint.qposadr[0] + 3] = (
            0.40 + 0.06 * row,
            -0.15 + 0.1 * col,
            0.05,
        )
    mujoco.mj_forward(model, data)


@pytest.mark.parametrize("task", TASKS)
def test_rendered_frame_is_not_blank_and_segments_everything(task: str) -> None:
    env = PandaTaskEnv(default_config(task, resolution=96, cameras=("front", "top"), n_objects=3))
    env.reset(seed=0)
    _spread_objects_on_table(env)
    frames = env._rig.render_all(env.data)
    for frame in frames:
        assert frame.rgb.std() > 10.0, f"{frame.camera} RGB looks blank"
        hit = frame.depth[frame.depth > 0]
        assert hit.size > 0.9 * frame.depth.size
        assert 0.05 < float(hit.min()) < float(hit.max()) < 25.0
    seen = set().union(*(set(np.unique(f.segmentation).tolist()) for f in frames))
    infos = {o.instance_id: o for o in env.object_infos()}
    assert min(infos) >= FIRST_OBJECT_ID
    expected = {ROBOT_ID, TABLE_ID} | set(infos)
    assert expected <= seen, f"missing ids {sorted(expected - seen)}"
    assert seen <= expected | {0}, f"ids of no listed object {sorted(seen - expected - {0})}"
    for instance_id in expected - {ROBOT_ID, TABLE_ID}:
        assert len(infos[instance_id].affordances) == 5
    env.close()


def test_collision_mesh_mode_renders_robot() -> None:
    env = _env("pour", mesh="collision", cameras=("front",), resolution=64)
    env.reset(seed=0)
    frame = env.frames()[0]
    assert ROBOT_ID in np.unique(frame.segmentation)
    assert frame.rgb.std() > 10.0
    env.close()


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"task": "stack"}, "'stack'"),
        ({"task": "push", "n_objects": 0}, "n_objects=0"),
        ({"task": "push", "n_objects": 4}, "n_objects=4"),
        ({"resolution": 0}, "got 0"),
        ({"cameras": ("side",)}, "'side'"),
        ({"mesh": "fancy"}, "'fancy'"),
    ],
)
def test_bad_config_names_the_value(kwargs: dict, fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        TaskConfig(**kwargs)


def test_config_round_trips() -> None:
    cfg = default_config("push", n_objects=3, resolution=64)
    assert TaskConfig.from_dict(cfg.as_dict()) == cfg


def test_images_render_only_when_read_and_only_the_passes_read() -> None:
    env = _env("push", cameras=("front", "top"))
    obs, info = env.reset(seed=3)
    assert env.images.rendered == {"rgb": 0, "depth": 0, "segmentation": 0}
    seg = info["segmentation"]["top"]
    assert env.images.rendered == {"rgb": 0, "depth": 0, "segmentation": 1}
    frames = env.frames()  # the rest of every camera; top's segmentation is not rendered again
    assert env.images.rendered == {"rgb": 2, "depth": 2, "segmentation": 2}
    assert np.array_equal(frames[1].segmentation, seg)
    assert obs["images"]["top"]["rgb"] is frames[1].rgb
    del obs, info
    expert = env.expert()
    for i in range(5):  # observations dropped at once: physics only
        env.step(expert.act(env.physics, i).action)
    assert env.images.rendered == {"rgb": 2, "depth": 2, "segmentation": 2}
    env.close()


def test_an_observation_kept_past_the_next_step_shows_its_own_step() -> None:
    env = _env("push")
    obs0, _ = env.reset(seed=5)
    expert = env.expert()
    reference = env.frames()[0].rgb.copy()  # rendered at reset, before anything moved
    env.reset(seed=5)
    kept, _ = env.reset(seed=5)
    for i in range(8):
        env.step(expert.act(env.physics, i).action)
    assert np.array_equal(kept["images"]["top"]["rgb"], reference)  # read only now
    assert not np.array_equal(env.frames()[0].rgb, reference)
    del obs0
    env.close()
