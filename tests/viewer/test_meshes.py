"""Mesh extraction from the recorded MJCF (no sim package involved)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import POUR, PUSH3

from analysis.replay import open_episode
from recorder.records import SceneBundle
from recorder.scene_meshes import triangle_count
from viewer.errors import SceneBuildError
from viewer.meshes import extract_meshes

_MJCF = """<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 .1" pos="0 0 -0.5"/>
    <geom name="table" type="box" size=".5 .5 .05" rgba=".6 .5 .4 1"/>
    <body name="arm" pos="1 0 0" quat="0.7071068 0 0 0.7071068">
      <geom type="box" size=".1 .1 .1" pos="0 0 0.2" rgba="1 0 0 1"/>
      <geom type="box" size=".1 .1 .1" group="3" rgba="0 0 1 1"/>
      <body name="hand" pos="0.5 0 0">
        <geom type="sphere" size=".05" rgba="1 0 0 1"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def test_every_recorded_robot_body_and_object_gets_a_mesh() -> None:
    for run in (POUR, PUSH3):
        with open_episode(run / "episode_0000.mcap") as ep:
            meshes = extract_meshes(ep.scene)
            bodies = {p.body for p in meshes.parts}
            robot = [b for b in ep.body_names if b.startswith("panda0_link")]
            assert set(robot) <= bodies
            assert {o.name for o in ep.info.objects} <= bodies
            assert None in bodies  # the table
            assert meshes.floor_z == pytest.approx(-0.75)
            assert 1_000 < triangle_count(meshes) < 20_000
            for p in meshes.parts:
                assert p.vertices.dtype == np.float32 and p.faces.max() < len(p.vertices)


def test_geoms_are_in_the_nearest_recorded_body_frame() -> None:
    scene = SceneBundle(mjcf_xml=_MJCF, assets={}, body_names=("arm",))
    meshes = extract_meshes(scene)
    by_body = {p.body: p for p in meshes.parts}
    assert set(by_body) == {None, "arm"}  # group-3 geom dropped; hand merged into arm
    arm = by_body["arm"]
    # box centred at z=0.2 in the arm frame, hand sphere at x=0.5: both in arm coordinates
    assert arm.vertices[:, 2].max() == pytest.approx(0.3, abs=1e-5)
    assert arm.vertices[:, 0].max() == pytest.approx(0.55, abs=1e-3)
    static = by_body[None]
    assert static.vertices[:, 2].max() == pytest.approx(0.05, abs=1e-6)  # table in world frame
    assert meshes.floor_z == pytest.approx(-0.5)


def test_uncompilable_scene_is_one_clear_error() -> None:
    scene = SceneBundle(
        mjcf_xml="<mujoco><worldbody><geom type='mesh' mesh='nope'/></worldbody></mujoco>",
        assets={},
        body_names=(),
    )
    with pytest.raises(SceneBuildError, match="does not compile"):
        extract_meshes(scene)


def test_geom_type_values_are_mujocos() -> None:
    import mujoco

    from recorder import scene_meshes as sm

    g = mujoco.mjtGeom
    assert (sm.GEOM_PLANE, sm.GEOM_SPHERE, sm.GEOM_CAPSULE, sm.GEOM_ELLIPSOID) == (
        g.mjGEOM_PLANE, g.mjGEOM_SPHERE, g.mjGEOM_CAPSULE, g.mjGEOM_ELLIPSOID,
    )
    assert (sm.GEOM_CYLINDER, sm.GEOM_BOX, sm.GEOM_MESH) == (
        g.mjGEOM_CYLINDER, g.mjGEOM_BOX, g.mjGEOM_MESH,
    )


def test_the_rollout_draws_the_viewers_meshes_without_importing_it() -> None:
    import ast

    from pipelines import rollout

    tree = ast.parse(Path(rollout.__file__).read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in modules if m.split(".")[0] == "viewer"}
    with open_episode(POUR / "episode_0000.mcap") as ep:
        ours = rollout.scene_parts(ep.scene)
        theirs = extract_meshes(ep.scene).parts
    assert [p.name for p in ours] == [p.name for p in theirs]
    for a, b in zip(ours, theirs, strict=True):
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
