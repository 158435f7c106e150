"""The viewer's meshes of a recorded scene: its MJCF attachment compiled with `mujoco`.

The geometry itself (triangles per recorded body, bounds) is `recorder.scene_meshes`,
shared with the Rerun export; this module only compiles the recording's own MJCF and
assets (never the sim package) and turns a compile failure into a `SceneBuildError`.
"""

from __future__ import annotations

import mujoco

from recorder.records import SceneBundle
from recorder.scene_meshes import SceneMeshes, scene_meshes
from viewer.errors import SceneBuildError


def compile_model(scene: SceneBundle) -> mujoco.MjModel:
    """Compiles the recorded MJCF with its assets.

    Raises:
        SceneBuildError: The MJCF does not compile (names the MuJoCo error).
    """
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
    model = compile_model(scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return scene_meshes(model, data, scene.body_names)
