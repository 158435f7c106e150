"""Offscreen rendering of the scene cameras: RGB, depth and true instance segmentation.

Rendering uses MuJoCo's EGL backend (`MUJOCO_GL=egl`, Mesa llvmpipe on a CPU). Shadows
and reflections are off; one `update_scene` serves the three render passes of a camera.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pipelines.sim.config import TaskConfig  # noqa: E402
from pipelines.sim.errors import SimError  # noqa: E402
from recorder.records import CameraFrame, CameraInfo  # noqa: E402

_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])
"""MuJoCo cameras look along -Z with +Y up; OpenCV looks along +Z with +Y down."""


class CameraRig:
    """Renders every configured camera of one model.

    Args:
        model: The compiled scene.
        config: Which cameras, resolution, mesh set and passes.
        segmentation_lut: (ngeom,) geom id -> instance id.
    """

    def __init__(self, model: mujoco.MjModel, config: TaskConfig, segmentation_lut: np.ndarray):
        self.model = model
        self.config = config
        size = config.resolution
        try:
            self._renderer = mujoco.Renderer(model, size, size)
        except mujoco.FatalError as err:
            raise SimError(
                f"cannot create an offscreen GL context ({err}); set MUJOCO_GL=egl before "
                "mujoco is first imported (importing `pipelines` first does it)"
            ) from err
        self._option = mujoco.MjvOption()
        groups = (0, 2) if config.mesh == "visual" else (2, 3)
        self._option.geomgroup[:] = 0
        for group in groups:
            self._option.geomgroup[group] = 1
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._far = np.float32(0.999 * model.vis.map.zfar * model.stat.extent)
        # Segmentation ids index the scene's geoms; keep a lookup padded for "no geom".
        self._lut = np.concatenate([segmentation_lut, np.zeros(1, np.uint16)])

    def close(self) -> None:
        """Releases the GL context; safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None  # type: ignore[assignment]

    def camera_info(self, data: mujoco.MjData, name: str) -> CameraInfo:
        """Intrinsics and the OpenCV-convention world pose of camera `name`."""
        size = self.config.resolution
        cam = self.model.camera(name)
        fovy = math.radians(float(cam.fovy[0]))
        focal = (size / 2.0) / math.tan(fovy / 2.0)
        R_world_cv = data.cam(name).xmat.reshape(3, 3) @ _MJ_TO_CV
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, R_world_cv.reshape(-1))
        pos = data.cam(name).xpos
        return CameraInfo(
            name=name,
            width=size,
            height=size,
            fx=focal,
            fy=focal,
            cx=size / 2.0,
            cy=size / 2.0,
            position=(float(pos[0]), float(pos[1]), float(pos[2])),
            wxyz=(float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])),
            mesh=self.config.mesh,
        )

    def passes(self) -> tuple[str, ...]:
        """The passes this rig renders: "rgb", then "depth" and "segmentation" if configured."""
        return ("rgb",) + (("depth",) if self.config.depth else ()) + (
            ("segmentation",) if self.config.segmentation else ())

    def render_passes(self, data: mujoco.MjData, name: str, passes: Sequence[str]) -> dict[str, np.ndarray]:
        """Renders only `passes` of camera `name` (each a separate GL pass after one
        `update_scene`). Depth is metres along the optical axis, 0 where the ray hits nothing."""
        renderer = self._renderer
        renderer.update_scene(data, name, self._option)
        out: dict[str, np.ndarray] = {}
        if "rgb" in passes:
            out["rgb"] = renderer.render()
        if "depth" in passes:
            renderer.enable_depth_rendering()
            depth = renderer.render().astype(np.float32, copy=False)
            renderer.disable_depth_rendering()
            depth[depth >= self._far] = 0.0  # nothing hit: 0, as depth cameras report it
            out["depth"] = depth
        if "segmentation" in passes:
            renderer.enable_segmentation_rendering()
            raw = renderer.render()
            renderer.disable_segmentation_rendering()
            geom_ids = np.where(raw[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), raw[..., 0], -1)
            out["segmentation"] = self._lut[geom_ids]
        return out

    def render(self, data: mujoco.MjData, name: str) -> CameraFrame:
        """Renders camera `name`: RGB always, depth and segmentation if configured."""
        out = self.render_passes(data, name, self.passes())
        return CameraFrame(camera=name, rgb=out["rgb"], depth=out.get("depth"),
                           segmentation=out.get("segmentation"))

    def render_all(self, data: mujoco.MjData) -> list[CameraFrame]:
        """Renders every configured camera."""
        return [self.render(data, name) for name in self.config.cameras]
