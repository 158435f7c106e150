"""Programmatic MJCF scenes: the Panda on a table, with lights, cameras and task objects.

A scene is one XML string plus a flat asset dict (mesh name -> bytes). Geom groups:
0 = Panda visual meshes, 3 = Panda collision meshes, 2 = everything else (table, objects).
Collision bits: robot 1, objects/cups/spheres 2, table and floor both; spheres never touch
the robot, so the held cup's beads only meet cups and the table.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from pipelines.sim import panda
from pipelines.sim.objects import ObjectKind, get_kind
from recorder.records import BACKGROUND_ID, FIRST_OBJECT_ID, ROBOT_ID, TABLE_ID

TABLE_TOP_Z = 0.0
"""The table surface is the z = 0 plane; the Panda base stands on it at the origin."""

CAMERAS: dict[str, dict[str, object]] = {
    # Facing the robot across the table, looking down at the workspace.
    "front": {"pos": (1.15, 0.0, 0.62), "target": (0.45, 0.0, 0.12), "fovy": 45.0},
    # Straight down over the workspace; image up = +x (away from the robot).
    "top": {
        "pos": (0.55, 0.0, 1.05),
        "target": (0.55, 0.0, 0.0),
        "fovy": 45.0,
        "up": (1.0, 0.0, 0.0),
    },
    # Close over the cups' workspace, so objects are large in the frames models see.
    "close": {"pos": (0.88, 0.0, 0.52), "target": (0.52, 0.0, 0.10), "fovy": 42.0},
}
"""Camera name -> position, look-at target, vertical field of view (deg), optional up."""


def lookat_xyaxes(pos: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Returns MuJoCo `xyaxes` (6,) for a camera at `pos` looking at `target`.

    MuJoCo cameras look along their -Z axis with +Y up in the image.
    """
    forward = target - pos
    forward = forward / np.linalg.norm(forward)
    x_axis = np.cross(forward, up)
    if np.linalg.norm(x_axis) < 1e-9:
        x_axis = np.cross(forward, np.array([1.0, 0.0, 0.0]))
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(x_axis, forward)
    return np.concatenate([x_axis, y_axis])


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """An object instance to place in a scene.

    Attributes:
        name: Unique instance (and MuJoCo body) name.
        kind: Its kind in the object library.
        rgba: Colour override, or None for the kind's colour.
    """

    name: str
    kind: ObjectKind
    rgba: tuple[float, float, float, float] | None = None

    @property
    def colour(self) -> tuple[float, float, float, float]:
        return self.rgba or self.kind.rgba


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)  # type: ignore[attr-defined]


def cup_geoms(
    name: str,
    rgba: tuple[float, ...],
    inner_radius: float,
    half_height: float,
    *,
    walls: int = 14,
    thickness: float = 0.004,
) -> str:
    """MJCF geoms of an open cylindrical cup centred at its body origin (axis +Z).

    Every dimension scales with its arguments: the geoms of (s r, s h, thickness s t) are
    those of (r, h, t) scaled by s about the origin.
    """
    radius = inner_radius + thickness / 2
    seg_half = math.pi * radius / walls * 1.15
    parts = [
        f'<geom name="{name}_bottom" class="scene_obj" type="cylinder" rgba="{_fmt(rgba)}" '
        f'size="{radius + thickness / 2:.5f} {thickness / 2:.5f}" pos="0 0 {-half_height:.5f}"/>'
    ]
    for i in range(walls):
        angle = 2 * math.pi * i / walls
        x, y = radius * math.cos(angle), radius * math.sin(angle)
        parts.append(
            f'<geom name="{name}_wall{i:02d}" class="scene_obj" type="box" rgba="{_fmt(rgba)}" '
            f'size="{thickness / 2:.5f} {seg_half:.5f} {half_height:.5f}" '
            f'pos="{x:.5f} {y:.5f} 0" euler="0 0 {angle:.5f}"/>'
        )
    return "\n".join(parts)


def object_geoms(spec: ObjectSpec, *, touches_robot: bool = False) -> str:
    """MJCF geoms of a solid object kind centred at its body origin.

    Args:
        spec: The object instance.
        touches_robot: Whether the Panda collides with it (push objects do; the pour
            task's spheres only meet cups and the table).
    """
    kind = spec.kind
    size = _fmt(kind.size)
    extra = ' contype="3" conaffinity="3" friction="0.4 0.005 0.0001"' if touches_robot else ""
    if kind.shape == "sphere":
        extra += ' condim="3" priority="1" friction="0.6 0.005 0.0001"'
    return (
        f'<geom name="{spec.name}_geom" class="scene_obj" type="{kind.shape}" size="{size}" '
        f'rgba="{_fmt(spec.colour)}" mass="{kind.mass}"{extra}/>'
    )


@dataclasses.dataclass(frozen=True)
class SceneXml:
    """A built scene.

    Attributes:
        xml: The MJCF document.
        objects: Object instances, in instance-id order.
        camera_names: Names of the cameras the scene defines.
    """

    xml: str
    objects: tuple[ObjectSpec, ...]
    camera_names: tuple[str, ...]

    def assets(self, *, mesh: str = "all") -> dict[str, bytes]:
        """Mesh assets the XML needs ("all"; or "collision" after `viewer_xml`)."""
        return panda.mesh_assets(mesh)

    def compile(self) -> mujoco.MjModel:
        """Compiles the scene into a MuJoCo model."""
        return mujoco.MjModel.from_xml_string(self.xml, self.assets())

    def viewer_xml(self) -> str:
        """The same scene with the visual meshes swapped for the collision meshes.

        Body names and structure are unchanged, so recorded body poses apply; only the
        ~140 kB of collision STL files are needed to rebuild it (the visual ones are 7 MB).
        """
        return self.xml.replace('file="visual_', 'file="collision_')


def build_scene(
    name: str,
    *,
    world_bodies: str,
    hand_bodies: str,
    objects: tuple[ObjectSpec, ...],
    offscreen_size: int,
    antialias: bool,
    timestep: float = 0.002,
) -> SceneXml:
    """Assembles a full scene around the Panda.

    Args:
        name: Model name.
        world_bodies: MJCF bodies placed in the world (objects, cups).
        hand_bodies: MJCF bodies attached to the Panda's last link (a held cup).
        objects: The object instances those bodies define, in instance-id order.
        offscreen_size: Largest image side any camera will render.
        antialias: Whether offscreen rendering uses multisampling (2x cost).
        timestep: Physics timestep, seconds.
    """
    frag = panda.mjcf_fragments()
    body = frag["body"]
    hook = "<site name='end_effector'"
    if hand_bodies:
        body = body.replace(hook, hand_bodies + "\n" + hook, 1)
    cams = []
    for cam_name, cam in CAMERAS.items():
        up = np.asarray(cam.get("up", (0.0, 0.0, 1.0)), dtype=float)
        xy = lookat_xyaxes(np.asarray(cam["pos"], float), np.asarray(cam["target"], float), up)
        cams.append(
            f'<camera name="{cam_name}" pos="{_fmt(cam["pos"])}" xyaxes="{_fmt(xy)}" '
            f'fovy="{cam["fovy"]}"/>'
        )
    size = max(int(offscreen_size), 64)
    xml = f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="implicitfast" cone="elliptic" impratio="2"/>
  <size nuser_actuator="5"/>
  <visual>
    <global offwidth="{size}" offheight="{size}"/>
    <quality offsamples="{4 if antialias else 0}" shadowsize="0"/>
    <map znear="0.02" zfar="20"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    {frag["asset"]}
    <texture name="floor_tex" type="2d" builtin="checker" rgb1=".25 .27 .30" rgb2=".20 .22 .25" width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="6 6" reflectance="0"/>
    <material name="table_mat" rgba="0.62 0.52 0.40 1"/>
  </asset>
  <default>
    {frag["default"]}
    <default class="scene_obj">
      <geom group="2" contype="2" conaffinity="2" condim="4" friction="0.8 0.02 0.001" solref="0.005 1"/>
    </default>
  </default>
  <worldbody>
    <light name="key" pos="0.6 -0.6 2.0" dir="-0.1 0.3 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <light name="fill" pos="0.4 0.8 1.6" dir="0 -0.4 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="floor_mat" group="2" contype="3" conaffinity="3"/>
    <geom name="table" type="box" size="0.62 0.75 0.375" pos="0.40 0 -0.375" material="table_mat" group="2" contype="3" conaffinity="3" friction="0.5 0.01 0.001"/>
    {"".join(cams)}
    {body}
    {world_bodies}
  </worldbody>
  <actuator>
    {frag["actuator"]}
  </actuator>
</mujoco>
"""
    return SceneXml(xml=xml, objects=objects, camera_names=tuple(CAMERAS))


def segmentation_lut(model: mujoco.MjModel, objects: tuple[ObjectSpec, ...]) -> np.ndarray:
    """Maps geom id -> segmentation instance id ((ngeom,) uint16).

    Ids: 0 background, 1 table, 2 robot, 3+ objects in `objects` order. An object
    attached to the robot (the held cup) keeps its own id.
    """
    body_to_instance = {}
    for offset, spec in enumerate(objects):
        body_to_instance[model.body(spec.name).id] = FIRST_OBJECT_ID + offset
    robot_root = model.body(panda.ROBOT_ROOT).id
    lut = np.full(model.ngeom, BACKGROUND_ID, dtype=np.uint16)
    for geom_id in range(model.ngeom):
        body_id = int(model.geom_bodyid[geom_id])
        instance = BACKGROUND_ID
        walk = body_id
        while walk != 0:
            if walk in body_to_instance:
                instance = body_to_instance[walk]
                break
            if walk == robot_root:
                instance = ROBOT_ID
                break
            walk = int(model.body_parentid[walk])
        if model.geom(geom_id).name == "table":
            instance = TABLE_ID
        lut[geom_id] = instance
    return lut


__all__ = ["ObjectSpec", "SceneXml", "build_scene", "cup_geoms", "get_kind", "segmentation_lut"]
