"""The viewer's meshes of a recorded scene: the recording's `/scene` meshes, or its MJCF
attachment compiled with `mujoco`.

The geometry itself (triangles per recorded body, bounds) is `recorder.scene_meshes`,
shared with the Rerun export; `extract_meshes` only compiles the recording's own MJCF and
assets (never the sim package) and turns a compile failure into a `SceneBuildError`.

An episode that carries `/scene` (a `foxglove.SceneUpdate` holding those same parts as
binary glTF, `recorder.foxglove_scene`) gives its meshes without any compiler:
`recorded_meshes` reads the glTF buffers with numpy, so the Rerun export needs neither
`mujoco` nor `trimesh`. Both are imported only when a function needs them.
"""

from __future__ import annotations

import dataclasses
import json
import struct
from typing import TYPE_CHECKING

import numpy as np

from recorder import schema
from recorder.errors import CorruptEpisodeError
from recorder.records import SceneBundle
from viewer.errors import SceneBuildError

if TYPE_CHECKING:
    import mujoco

    from analysis.replay import Episode
    from recorder.scene_meshes import SceneMeshes

_GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_COMPONENTS = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC3": 3}


@dataclasses.dataclass(frozen=True)
class RecordedMesh:
    """One mesh of a recorded `/scene` (a `recorder.rerun_static.MeshLike`).

    Attributes:
        body: The recorded body the vertices are attached to (None: static, world frame).
        vertices: (V, 3) float32 in the body frame.
        faces: (F, 3) uint32 vertex indices.
        rgba: Colour, 4 floats in [0, 1].
    """

    body: str | None
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


def compile_model(scene: SceneBundle) -> mujoco.MjModel:
    """Compiles the recorded MJCF with its assets.

    Raises:
        SceneBuildError: The MJCF does not compile (names the MuJoCo error).
    """
    import mujoco

    try:
        return mujoco.MjModel.from_xml_string(scene.mjcf_xml, dict(scene.assets))
    except ValueError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "unknown error"
        raise SceneBuildError(f"the recorded scene does not compile: {first}") from err


def extract_meshes(scene: SceneBundle) -> SceneMeshes:
    """Returns the visible geometry of a recorded scene, grouped by recorded body.

    Args:
        scene: The recording's scene bundle (MJCF, mesh assets, recorded body names).

    Raises:
        SceneBuildError: The MJCF does not compile.
    """
    import mujoco

    from recorder.scene_meshes import scene_meshes

    model = compile_model(scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return scene_meshes(model, data, scene.body_names)


def glb_triangles(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float32, faces (F, 3) uint32) of a binary glTF holding one triangle
    mesh without node transforms (as `recorder.foxglove_scene.glb` writes it).

    Raises:
        ValueError: Not such a glTF.
    """
    if len(data) < 20 or data[:4] != _GLB_MAGIC:
        raise ValueError("not a binary glTF")
    json_len, json_type = struct.unpack_from("<II", data, 12)
    if json_type != _JSON_CHUNK:
        raise ValueError("binary glTF without its JSON chunk first")
    doc = json.loads(data[20 : 20 + json_len])
    at = 20 + json_len
    bin_len, bin_type = struct.unpack_from("<II", data, at)
    if bin_type != _BIN_CHUNK:
        raise ValueError("binary glTF without a binary chunk")
    blob = memoryview(data)[at + 8 : at + 8 + bin_len]
    if any("matrix" in n or "rotation" in n or "translation" in n or "scale" in n
           for n in doc.get("nodes", [])):  # fmt: skip
        raise ValueError("binary glTF with node transforms")
    (prim,) = [p for m in doc["meshes"] for p in m["primitives"]]
    if prim.get("mode", 4) != 4:
        raise ValueError("binary glTF primitive is not a triangle list")

    def accessor(k: int) -> np.ndarray:
        acc = doc["accessors"][k]
        view = doc["bufferViews"][acc["bufferView"]]
        width = _WIDTH[acc["type"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        flat = np.frombuffer(blob, dtype, acc["count"] * width, start)
        return flat.reshape(acc["count"], width)

    vertices = accessor(prim["attributes"]["POSITION"]).astype(np.float32)
    faces = accessor(prim["indices"]).astype(np.uint32).reshape(-1, 3)
    return vertices, faces


def recorded_meshes(ep: Episode) -> tuple[RecordedMesh, ...] | None:
    """The meshes of an episode's `/scene` message, or None if it records none.

    Raises:
        CorruptEpisodeError: A mesh of `/scene` is not a readable binary glTF.
    """
    if schema.SCENE_TOPIC not in ep.topics():
        return None
    parts = []
    for _, update in ep.records(schema.SCENE_TOPIC):
        for entity in update.entities:
            body = None if entity.frame_id == schema.WORLD_FRAME else entity.frame_id
            for model in entity.models:
                try:
                    vertices, faces = glb_triangles(model.data)
                except (ValueError, KeyError, IndexError, struct.error) as err:
                    raise CorruptEpisodeError(f"{ep.path} {schema.SCENE_TOPIC}: mesh of "
                                              f"{entity.frame_id!r} unreadable ({err})") from err  # fmt: skip
                c = model.color
                parts.append(RecordedMesh(body, vertices, faces, (c.r, c.g, c.b, c.a)))
        break  # one SceneUpdate, written at time 0
    return tuple(parts)
