"""Triangle meshes of a recorded scene, per recorded body, from its compiled MJCF model.

Both the Rerun sink's callers (the rollout, the `.rrd` export) and the viewer draw the
recorded scene, so the geometry lives here, below all of them. The recorder never imports
`mujoco` (it knows no sim), so callers compile the recorded MJCF and pass the model and its
forward-kinematics data in (`viewer.meshes.extract_meshes` does it for a `SceneBundle`).

Every visible geom becomes triangles expressed in the frame of the nearest recorded body
(`SceneBundle.body_names`), so posing that body with the recorded `/tf` transform places
them. Geoms of bodies with no recorded ancestor are static and come out in the world
frame. Geoms of one body with one colour are merged, so a viewer sends a few dozen meshes,
not hundreds of geoms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh.creation

VISIBLE_GROUPS: frozenset[int] = frozenset({0, 1, 2})
"""Geom groups MuJoCo shows by default; group 3+ holds the Panda's collision geoms."""

GEOM_PLANE, GEOM_SPHERE, GEOM_CAPSULE, GEOM_ELLIPSOID, GEOM_CYLINDER, GEOM_BOX, GEOM_MESH = (
    0, 2, 3, 4, 5, 6, 7,
)
"""MuJoCo's `mjtGeom` values of the geom types drawn here (part of MuJoCo's stable API)."""

CompiledModel = Any
"""A compiled `mujoco.MjModel` (geom, body, material and mesh arrays are read)."""
ForwardData = Any
"""Its `mujoco.MjData` after `mj_forward` (world poses of geoms and bodies are read)."""


@dataclasses.dataclass(frozen=True)
class MeshPart:
    """Merged triangles of one body's geoms of one colour.

    Attributes:
        body: The recorded body the vertices are attached to, or None for static world
            geometry (table, fixed scenery).
        name: A unique scene name for the part, e.g. "panda0_link1/0".
        vertices: (V, 3) float32 in the body frame (world frame when `body` is None).
        faces: (F, 3) uint32 vertex indices, counter-clockwise seen from outside.
        rgba: Colour, 4 floats in [0, 1].
    """

    body: str | None
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class SceneMeshes:
    """Everything drawable of a scene.

    Attributes:
        parts: Every mesh part, static ones first.
        floor_z: Height of the lowest ground plane in the MJCF (0 if it has none).
        bounds: (2, 3) world-space min and max corner of every part at the model's
            initial pose.
        focus: (2, 3) the same for the parts attached to recorded bodies (robot and
            objects): what the initial view frames.
    """

    parts: tuple[MeshPart, ...]
    floor_z: float
    bounds: np.ndarray
    focus: np.ndarray


def _primitive(geom_type: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Returns (vertices, faces) of a primitive geom in its own frame, or None."""
    if geom_type == GEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size[:3])
    elif geom_type == GEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=float(size[0]))
    elif geom_type == GEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
    elif geom_type == GEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(
            radius=float(size[0]), height=2 * float(size[1]), sections=20
        )
    elif geom_type == GEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * float(size[1]), radius=float(size[0]))
    else:
        return None
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


def _geom_triangles(model: CompiledModel, g: int) -> tuple[np.ndarray, np.ndarray] | None:
    if int(model.geom_type[g]) == GEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return (
            np.asarray(model.mesh_vert[v0 : v0 + nv], np.float64),
            np.asarray(model.mesh_face[f0 : f0 + nf], np.int64),
        )
    return _primitive(int(model.geom_type[g]), np.asarray(model.geom_size[g]))


def _anchor(model: CompiledModel, body: int, recorded: set[str]) -> int | None:
    """Returns the nearest body at or above `body` whose pose is recorded, or None."""
    while body > 0:
        if model.body(body).name in recorded:
            return body
        body = int(model.body_parentid[body])
    return None


def _geom_rgba(model: CompiledModel, g: int) -> np.ndarray:
    if int(model.geom_matid[g]) >= 0:
        return np.array(model.mat_rgba[int(model.geom_matid[g])], np.float64)
    return np.array(model.geom_rgba[g], np.float64)


def scene_meshes(
    model: CompiledModel, data: ForwardData, body_names: Sequence[str]
) -> SceneMeshes:
    """Returns the visible geometry of a compiled scene, grouped by recorded body.

    Args:
        model: The compiled MJCF (`mujoco.MjModel`).
        data: Its `mujoco.MjData` after `mj_forward` (the initial pose).
        body_names: The recorded bodies (`SceneBundle.body_names`) geoms are attached to.
    """
    recorded = set(body_names)
    groups: dict[tuple[str | None, tuple[float, ...]], list[tuple[np.ndarray, np.ndarray]]] = {}
    floor_z: float | None = None
    for g in range(model.ngeom):
        if int(model.geom_group[g]) not in VISIBLE_GROUPS:
            continue
        if int(model.geom_type[g]) == GEOM_PLANE:
            z = float(data.geom_xpos[g][2])
            floor_z = z if floor_z is None else min(floor_z, z)
            continue
        rgba = _geom_rgba(model, g)
        if rgba[3] <= 0.0:
            continue
        tri = _geom_triangles(model, g)
        if tri is None:
            continue
        verts, faces = tri
        R_world_geom = np.asarray(data.geom_xmat[g]).reshape(3, 3)
        world = verts @ R_world_geom.T + np.asarray(data.geom_xpos[g])
        anchor = _anchor(model, int(model.geom_bodyid[g]), recorded)
        if anchor is None:
            local, body_name = world, None
        else:
            R_world_body = np.asarray(data.xmat[anchor]).reshape(3, 3)
            local = (world - np.asarray(data.xpos[anchor])) @ R_world_body
            body_name = model.body(anchor).name
        key = (body_name, tuple(np.round(rgba, 3)))
        groups.setdefault(key, []).append((local, faces))
    parts: list[MeshPart] = []
    corners: list[np.ndarray] = []
    moving: list[np.ndarray] = []
    counters: dict[str | None, int] = {}
    for (body, rgba), pieces in sorted(groups.items(), key=lambda kv: (kv[0][0] or "", kv[0][1])):
        offsets = np.cumsum([0] + [len(v) for v, _ in pieces[:-1]])
        verts = np.concatenate([v for v, _ in pieces]).astype(np.float32)
        faces = np.concatenate([f + o for (_, f), o in zip(pieces, offsets, strict=True)])
        n = counters.get(body, 0)
        counters[body] = n + 1
        parts.append(
            MeshPart(
                body=body,
                name=f"{body or 'static'}/{n}",
                vertices=verts,
                faces=faces.astype(np.uint32),
                rgba=(float(rgba[0]), float(rgba[1]), float(rgba[2]), float(rgba[3])),
            )
        )
        if body is None:
            corners.append(verts)
        else:
            b = model.body(body).id
            R = np.asarray(data.xmat[b]).reshape(3, 3)
            corners.append(verts @ R.T + np.asarray(data.xpos[b]))
            moving.append(corners[-1])
    parts.sort(key=lambda p: p.body is not None)
    return SceneMeshes(
        parts=tuple(parts),
        floor_z=floor_z or 0.0,
        bounds=_bounds(corners),
        focus=_bounds(moving or corners),
    )


def _bounds(points: list[np.ndarray]) -> np.ndarray:
    allv = np.concatenate(points) if points else np.zeros((1, 3))
    return np.stack([allv.min(axis=0), allv.max(axis=0)])


def triangle_count(meshes: SceneMeshes) -> int:
    """Total number of triangles of every part."""
    return sum(len(p.faces) for p in meshes.parts)
