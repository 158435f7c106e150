"""pour-hard: the scene distribution and its splits, the pool model, facts, success."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from pipelines.sim import clutter
from pipelines.sim.config import SPLITS, TaskConfig, default_config
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.objects import get_kind
from pipelines.sim.pour import sphere_names

CHEAP = {"resolution": 32, "cameras": ("top",), "depth": False}


def _in(hue: float, bands: tuple[tuple[float, float], ...]) -> bool:
    return any(a <= hue < b for a, b in bands)


def _layouts(split: str, n: int) -> list[tuple[clutter.Placement, tuple[clutter.Placement, ...]]]:
    rng = np.random.default_rng(123)
    out = []
    for _ in range(n):
        target_xy = np.array([rng.uniform(0.45, 0.62), rng.uniform(-0.18, 0.18)])
        start_xy = np.array([rng.uniform(0.40, 0.50), rng.uniform(-0.10, 0.10)])
        out.append(clutter.sample_layout(rng, split, target_xy, start_xy))
    return out


RESERVED_HUES = clutter.TARGET_HUES["ood"] + clutter.DISTRACTOR_HUES["ood"]


@pytest.mark.parametrize("split", SPLITS)
def test_splits_keep_the_reserved_colours_and_kind_out_of_train(split: str) -> None:
    colour_ood, kind_ood = clutter.colour_split(split) == "ood", clutter.kind_is_ood(split)
    counts = {"lookalike": 0, "twin": 0, "other": 0}
    for target, distractors in _layouts(split, 1000):
        assert target.kind in clutter.TARGET_KINDS
        assert 1 <= len(distractors) <= 3
        assert len({p.kind for p in distractors}) == len(distractors)
        kinds = [p.kind for p in distractors]
        assert (clutter.OOD_KIND in kinds) == kind_ood  # every ood-kind scene has one
        for p in (target, *distractors):
            assert _in(p.hue, RESERVED_HUES) == colour_ood, (split, p)
        # the target's cue holds: no other vessel wears a target colour
        target_bands = clutter.TARGET_HUES["train"] + clutter.TARGET_HUES["ood"]
        assert _in(target.hue, target_bands)
        for p in distractors:
            counts[p.role] += 1
            vessel = clutter.is_vessel(get_kind(p.kind))
            assert (p.role == "lookalike") == vessel
            assert _in(p.hue, target_bands) == (p.role == "twin")
        # nothing overlaps, everything is on the table in the close camera's view
        items = (target, *distractors)
        for i, a in enumerate(items):
            for b in items[i + 1:]:
                gap = np.linalg.norm(np.subtract(a.xy, b.xy)) - a.footprint - b.footprint
                assert gap >= clutter.OBJECT_GAP - 1e-9
    assert min(counts.values()) > 100  # each kind of distraction is common


def test_train_never_draws_a_reserved_hue_even_at_the_band_edges() -> None:
    hues = [p.hue for t, ds in _layouts("train", 2000) for p in (t, *ds)]
    assert not any(_in(h, RESERVED_HUES) for h in hues)
    ood = [p.hue for t, ds in _layouts("ood", 500) for p in (t, *ds)]
    assert all(_in(h, RESERVED_HUES) for h in ood)


def test_a_colour_split_recolours_the_same_scenes() -> None:
    """ood-colour (ood) scenes are the train (ood-kind) scenes of the same draws, recoloured:
    a paired comparison of colour generalisation."""
    for base, recoloured in (("train", "ood-colour"), ("ood-kind", "ood")):
        for (t0, d0), (t1, d1) in zip(_layouts(base, 200), _layouts(recoloured, 200), strict=True):
            for a, b in zip((t0, *d0), (t1, *d1), strict=True):
                assert (a.name, a.role, a.scale, a.xy) == (b.name, b.role, b.scale, b.xy)
                assert a.hue != b.hue


def test_same_seed_same_scene_and_seeds_differ() -> None:
    env = PandaTaskEnv(default_config("pour-hard", **CHEAP))
    facts = []
    for seed in (4, 4, 5):
        env.reset(seed=seed)
        facts.append((json.dumps(env.task.facts(), sort_keys=True), env.model.geom_rgba.copy(),
                      env.model.geom_size.copy(), env.data.qpos.copy()))
    env.close()
    assert facts[0][0] == facts[1][0]
    assert all(np.array_equal(a, b) for a, b in zip(facts[0][1:], facts[1][1:], strict=True))
    assert facts[0][0] != facts[2][0]


def test_the_scaled_pool_model_equals_the_compiled_episode_scene() -> None:
    """Runtime scaling/colouring of the pool bodies gives the model a viewer rebuilds from
    `scene_bundle()` (sizes, bounding volumes and colours, to the XML's printed digits)."""
    env = PandaTaskEnv(default_config("pour-hard", **CHEAP))
    env.reset(seed=2)
    scales = [p.scale for p in (env.task.target, *env.task.distractors)]
    assert any(abs(s - 1.0) > 0.02 for s in scales)
    compiled = env.task.episode_scene(env.scene_xml).compile()
    mujoco.mj_forward(compiled, mujoco.MjData(compiled))
    live = env.model
    for field in ("geom_size", "geom_pos", "geom_rbound", "geom_aabb", "geom_rgba", "body_pos",
                  "body_ipos"):
        np.testing.assert_allclose(getattr(live, field), getattr(compiled, field), atol=2e-5,
                                   err_msg=field)
    # Bounding-volume trees live in each body's inertial frame, whose x/y axes a round
    # vessel leaves free (the compiler picks other ones), so compare what they decide: the
    # contacts of spheres set against each vessel's outer wall, same in both models.
    vessels = [p for p in (env.task.target, *env.task.distractors) if p.role != "other"
               and p.role != "twin"]
    datas = [mujoco.MjData(m) for m in (live, compiled)]
    qpos = env.data.qpos.copy()
    names = sphere_names()
    for i, name in enumerate(names):
        p = vessels[i % len(vessels)]
        outer = (clutter.VESSEL_DIMS[p.kind][0] + clutter.WALL) * p.scale
        angle = 2 * np.pi * i / len(names) + 0.3
        spot = np.array(env.data.body(p.name).xpos) + (outer + 0.0085) * np.array(
            [np.cos(angle), np.sin(angle), 0.0])
        adr = live.joint(live.body(name).jntadr[0]).qposadr[0]
        qpos[adr : adr + 3] = spot
    contacts = []
    for model, data in zip((live, compiled), datas, strict=True):
        data.qpos[:] = qpos
        mujoco.mj_forward(model, data)
        contacts.append(sorted((int(c.geom1), int(c.geom2)) for c in data.contact[: data.ncon]))
    assert len(contacts[0]) >= len(names) // 2
    assert contacts[0] == contacts[1]
    # Multi-geom pairs go through the trees (midphase): set each vessel against the held cup.
    cup_pos, _ = env.physics.site_pose("cup_frame")
    for p in vessels:
        outer = (clutter.VESSEL_DIMS[p.kind][0] + clutter.WALL) * p.scale
        pairs = []
        for model, data in zip((live, compiled), datas, strict=True):
            body = model.body(p.name)
            saved = body.pos.copy()
            body.pos[:] = cup_pos + [0.0, outer + 0.033, 0.0]
            mujoco.mj_forward(model, data)
            geoms = set(range(model.body_geomadr[body.id], model.body_geomadr[body.id] + model.body_geomnum[body.id]))
            pairs.append(sorted((int(c.geom1), int(c.geom2)) for c in data.contact[: data.ncon]
                                if {int(c.geom1), int(c.geom2)} & geoms))
            body.pos[:] = saved
        assert pairs[0], p.name
        assert pairs[0] == pairs[1], p.name
    env.close()


def test_object_infos_list_the_placed_objects_with_episode_colours() -> None:
    env = PandaTaskEnv(default_config("pour-hard", **CHEAP))
    _, info = env.reset(seed=1)
    facts = info["task"]
    infos = {o.name: o for o in env.object_infos()}
    placed = [facts["target"], *facts["distractors"]]
    assert set(infos) == {"held_cup", *sphere_names(), *(p["name"] for p in placed)}
    for p in placed:
        assert infos[p["name"]].kind == p["kind"]
        assert infos[p["name"]].rgba == tuple(p["rgba"])
    assert facts["target_kind"] == facts["target"]["kind"]
    assert facts["distractor_kinds"] == [p["kind"] for p in facts["distractors"]]
    assert facts["split"] == "train"
    env.close()


def test_spheres_in_a_lookalike_are_no_success() -> None:
    env = PandaTaskEnv(default_config("pour-hard", **CHEAP))
    env.reset(seed=3)
    vessels = [p for p in env.task.distractors if p.role == "lookalike"]
    assert vessels
    for name, target in ((vessels[0].name, False), (env.task.target.name, True)):
        centre = env.data.body(name).xpos.copy()
        for i, sphere in enumerate(sphere_names()):
            adr = env.model.joint(env.model.body(sphere).jntadr[0]).qposadr[0]
            env.data.qpos[adr : adr + 3] = centre + [0.01 * (i % 3 - 1), 0.01 * (i // 3 % 3 - 1), 0.0]
        mujoco.mj_forward(env.model, env.data)
        evaluation = env.task.evaluate(env.physics)
        assert evaluation.success == target
        assert evaluation.terms["spheres_in_distractor_vessels"] == (0.0 if target else 12.0)
        assert evaluation.terms["spheres_in_target"] == (12.0 if target else 0.0)
    env.close()


def test_expert_pours_into_the_target_on_an_ood_scene() -> None:
    env = PandaTaskEnv(default_config("pour-hard", resolution=16, cameras=("top",), depth=False,
                                      segmentation=False, split="ood"))
    _, info = env.reset(seed=0)
    expert = env.expert()
    truncated, i = False, 0
    while not truncated:
        _, reward, _, truncated, info = env.step(expert.act(env.physics, i).action)
        i += 1
    assert info["success"] and reward >= 50.0
    assert info["reward_terms"]["spheres_in_distractor_vessels"] == 0.0
    env.close()


@pytest.mark.parametrize(
    "kwargs, fragment",
    [({"task": "pour-hard", "split": "test"}, "'test'"), ({"task": "pour", "split": "ood"}, "pour-hard and act only")],
)
def test_bad_split_names_the_value(kwargs: dict, fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        TaskConfig(**kwargs)


def test_split_is_recorded_for_pour_hard_only() -> None:
    assert "split" not in default_config("pour").as_dict()
    cfg = default_config("pour-hard", split="ood-kind")
    assert cfg.as_dict()["split"] == "ood-kind"
    assert TaskConfig.from_dict(cfg.as_dict()) == cfg


def test_a_recorded_episode_lists_and_segments_the_distractors(tmp_path) -> None:
    """Through the recorder and back: object infos, true segmentation ids, facts, scene."""
    from analysis.replay import open_episode
    from pipelines import rollout

    env = PandaTaskEnv(default_config("pour-hard", resolution=64, cameras=("close",),
                                      episode_seconds=0.5, split="ood"))
    result = rollout.run_episode(env, seed=1, path=tmp_path / "episode_0000.mcap")
    facts = env.task.facts()
    env.close()
    with open_episode(result.path) as ep:
        objects = {o.name: o for o in ep.info.objects}
        placed = [facts["target"], *facts["distractors"]]
        for p in placed:
            assert objects[p["name"]].kind == p["kind"] and objects[p["name"]].rgba == tuple(p["rgba"])
        assert ep.info.config["task_facts"]["distractor_kinds"] == facts["distractor_kinds"]
        assert ep.info.config["split"] == "ood"
        seen = set(np.unique(ep.frame("close", step=0).segmentation).tolist())
        for p in placed:  # each placed object shows with its own id, parked ones never
            assert objects[p["name"]].instance_id in seen, p["name"]
        assert seen - {0, 1, 2} <= {o.instance_id for o in objects.values()}
        target_rgba = 'rgba="' + " ".join(f"{v:.6g}" for v in facts["target"]["rgba"])
        assert target_rgba in ep.scene.mjcf_xml
