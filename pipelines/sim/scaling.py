"""Runtime recolouring and uniform scaling of pool bodies, from their compiled arrays.

A task whose scene holds a pool of objects (`pour-hard`, `act`) compiles one model and, per
episode, scales and colours the bodies it places: one model (and GL context) serves every
scene. Scaling by s about the body origin multiplies geom sizes, offsets and bounding
volumes by s, the body's mass by s^3 and its inertia by s^5 (constant density), as a model
compiled at that scale has them.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True)
class _Nominal:
    """A body's compiled arrays at scale 1."""

    geoms: slice
    size: np.ndarray
    pos: np.ndarray
    rbound: np.ndarray
    aabb: np.ndarray
    ipos: np.ndarray
    mass: float
    inertia: np.ndarray
    bvh: slice
    bvh_aabb: np.ndarray


class BodyScaler:
    """Scales and colours named bodies of one compiled model.

    Args:
        model: The model; its arrays for `names` are taken as scale 1.
        names: The pool's body names.
    """

    def __init__(self, model: mujoco.MjModel, names: tuple[str, ...]) -> None:
        self.model = model
        self._nominal: dict[str, _Nominal] = {}
        for name in names:
            body = model.body(name).id
            start = int(model.body_geomadr[body])
            g = slice(start, start + int(model.body_geomnum[body]))
            adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
            b = slice(max(adr, 0), max(adr, 0) + (num if adr >= 0 else 0))
            self._nominal[name] = _Nominal(
                g, model.geom_size[g].copy(), model.geom_pos[g].copy(),
                model.geom_rbound[g].copy(), model.geom_aabb[g].copy(),
                model.body_ipos[body].copy(), float(model.body_mass[body]),
                model.body_inertia[body].copy(), b, model.bvh_aabb[b].copy())

    def apply(self, name: str, rgba: tuple[float, ...], scale: float) -> None:
        """Colours body `name` and scales it by `scale` about its origin. Call
        `mujoco.mj_setConst` afterwards where masses matter (free bodies)."""
        nom, model = self._nominal[name], self.model
        body = model.body(name).id
        model.geom_rgba[nom.geoms] = rgba
        model.geom_size[nom.geoms] = nom.size * scale
        model.geom_pos[nom.geoms] = nom.pos * scale
        model.geom_rbound[nom.geoms] = nom.rbound * scale
        model.geom_aabb[nom.geoms] = nom.aabb * scale
        model.body_ipos[body] = nom.ipos * scale
        model.body_mass[body] = nom.mass * scale**3
        model.body_inertia[body] = nom.inertia * scale**5
        model.bvh_aabb[nom.bvh] = nom.bvh_aabb * scale


__all__ = ["BodyScaler"]
