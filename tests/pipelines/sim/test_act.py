"""act: the scene distribution and its kind sets, the scaled pool model, and actions whose
outcomes show affordances physically (rolling, sinking in, entering)."""

from __future__ import annotations

import colorsys
import json

import numpy as np
import pytest

from pipelines.sim import act_scenes as scenes
from pipelines.sim.config import default_config
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.objects import get_kind
from recorder.records import AFFORDANCES

CHEAP = {"resolution": 16, "cameras": ("close",), "depth": False, "segmentation": False}


def _layouts(split: str, n: int) -> list[scenes.Layout]:
    return [scenes.sample_layout(np.random.default_rng(seed), split) for seed in range(n)]


def test_kind_sets_are_disjoint_cover_every_kind_and_each_holds_every_affordance() -> None:
    a, b = (set(scenes.KIND_SETS[k]) for k in ("kinds-a", "kinds-b"))
    assert not a & b and a | b == set(scenes.ACT_KINDS)
    for kinds in (a, b):
        held = np.array([get_kind(k).affordances for k in kinds]).max(axis=0)
        assert held.tolist() == [1] * len(AFFORDANCES), kinds


def test_splits_draw_only_their_kinds_and_appearance_is_no_shortcut() -> None:
    for split in ("kinds-a", "kinds-b"):
        for layout in _layouts(split, 300):
            kinds = {p.kind for p in (layout.target, *layout.others)}
            assert kinds <= set(scenes.KIND_SETS[split])
    layouts = _layouts("train", 2000)
    targets = [lay.target for lay in layouts]
    assert {t.kind for t in targets} == set(scenes.ACT_KINDS)
    # Every kind wears every colour: the hue of a kind's targets spreads over the wheel.
    for kind in ("cup", "ball", "towel"):
        hues = [colorsys.rgb_to_hsv(*t.rgba[:3])[0] for t in targets if t.kind == kind]
        assert np.histogram(hues, bins=4, range=(0, 1))[0].min() > 0, kind
    scales = np.array([t.scale for t in targets])
    assert scales.min() >= scenes.SCALES[0] and scales.max() <= scenes.SCALES[1]
    assert scales.std() > 0.05
    assert {lay.action for lay in layouts} == set(scenes.ACTIONS)
    assert all(lay.action == "poke" for lay in layouts if lay.target.kind == "paper")
    counts = np.bincount([len(lay.others) for lay in layouts])
    assert len(counts) == 3 and counts.min() > 100


def test_objects_are_in_view_and_apart() -> None:
    for layout in _layouts("train", 500):
        placed = (layout.target, *layout.others)
        for i, p in enumerate(placed):
            radius = scenes.footprint(get_kind(p.kind), p.scale)
            assert scenes.in_view(np.array(p.xy), radius) or p is layout.target
            for q in placed[i + 1 :]:
                gap = np.linalg.norm(np.subtract(p.xy, q.xy))
                assert gap >= radius + scenes.footprint(get_kind(q.kind), q.scale)


def test_scaled_free_bodies_match_a_compiled_episode_scene() -> None:
    """Runtime scaling gives the masses and inertias a model compiled at that scale has."""
    env = PandaTaskEnv(default_config("act", **CHEAP))
    env.reset(seed=1)
    placed = env.task._placed()
    assert any(abs(p.scale - 1.0) > 0.05 for p in placed.values())
    compiled = env.task.episode_scene(env.scene_xml).compile()
    for name in placed:
        live_id, comp_id = env.model.body(name).id, compiled.body(name).id
        for field in ("body_mass", "body_inertia"):
            np.testing.assert_allclose(getattr(env.model, field)[live_id],
                                       getattr(compiled, field)[comp_id], rtol=2e-3,
                                       err_msg=f"{name} {field}")
    env.close()


def test_same_seed_same_scene_and_facts_name_the_acted_on_object() -> None:
    env = PandaTaskEnv(default_config("act", **CHEAP))
    facts = []
    for seed in (3, 3, 4):
        _, info = env.reset(seed=seed)
        facts.append(json.dumps(info["task"], sort_keys=True))
        infos = {o.instance_id: o for o in env.object_infos()}
        target = info["task"]["target_instance_id"]
        assert infos[target].kind == info["task"]["target_kind"]
        assert list(infos[target].affordances) == info["task"]["target_affordances"]
        assert len(infos) == 1 + len(info["task"]["others"])
    env.close()
    assert facts[0] == facts[1] != facts[2]


def _run(seed: int) -> dict:
    env = PandaTaskEnv(default_config("act", **CHEAP))
    _, info = env.reset(seed=seed)
    expert, truncated, step, events = env.expert(), False, 0, []
    while not truncated:
        _, _, _, truncated, info = env.step(expert.act(env.physics, step).action)
        events += info["events"]
        step += 1
    env.close()
    return {**info["task"], **info["reward_terms"], "success": info["success"], "events": events}


# Seeds (found with the expert): 39 pushes a ball, 23 a cube; 32 pokes a sponge, 15 a cube;
# 6 pokes a glass.
@pytest.fixture(scope="module")
def outcomes() -> dict[int, dict]:
    return {seed: _run(seed) for seed in (39, 23, 32, 15, 6)}


def test_the_expert_succeeds_at_both_actions(outcomes: dict[int, dict]) -> None:
    expected = {39: ("ball", "push"), 23: ("cube", "push"), 32: ("sponge", "poke"),
                15: ("cube", "poke"), 6: ("glass", "poke")}
    for seed, (kind, action) in expected.items():
        got = outcomes[seed]
        assert (got["target_kind"], got["action"]) == (kind, action), seed
        assert got["success"] and got["on_table"] == 1.0, seed


def test_a_pushed_ball_rolls_on_and_a_pushed_cube_stops(outcomes: dict[int, dict]) -> None:
    ball, cube = outcomes[39], outcomes[23]
    assert ball["travel_after_release"] > 0.05 and "rolled:obj_ball" in ball["events"]
    assert cube["travel_after_release"] < 0.01 and not any(e.startswith("rolled") for e in cube["events"])
    assert cube["displacement"] > 0.05


def test_a_poke_sinks_into_a_sponge_stops_on_a_cube_and_enters_a_glass(outcomes: dict[int, dict]) -> None:
    sponge, cube, glass = outcomes[32], outcomes[15], outcomes[6]
    assert sponge["sink_depth"] > 0.01 and "squeezed:obj_sponge" in sponge["events"]
    assert cube["sink_depth"] < 0.003 and cube["touched"] == 1.0
    assert glass["entered"] == 1.0 and "inside:obj_glass" in glass["events"]
    assert glass["displacement"] < 0.01


def test_observe_draws_the_train_scenes_and_its_hover_touches_nothing() -> None:
    """Split "observe" (episodes without object interaction): train's scene of each seed,
    the tool passing over every object; success means no robot contact with any object."""
    for seed in range(50):
        train, observe = (scenes.sample_layout(np.random.default_rng(seed), split) for split in ("train", "observe"))
        assert (observe.target, observe.others, observe.direction) == (train.target, train.others, train.direction)
        assert observe.action == scenes.HOVER
    env = PandaTaskEnv(default_config("act", split="observe", **CHEAP))
    _, info = env.reset(seed=2)  # a can between a cup and a mug, the tallest kinds but the glass
    assert info["task"]["action"] == scenes.HOVER and len(info["task"]["others"]) == 2
    expert, truncated, step, lowest = env.expert(), False, 0, np.inf
    while not truncated:
        _, _, _, truncated, info = env.step(expert.act(env.physics, step).action)
        lowest = min(lowest, float(env.physics.data.site("tool_tip").xpos[2]))
        step += 1
    env.close()
    assert info["success"] and info["reward_terms"]["touched"] == 0.0
    assert info["reward_terms"]["largest_displacement"] < 0.005
    assert lowest < 0.25  # it came down among the objects' heights, into the close camera's view
