"""Task `pour-hard`: `pour` into a target vessel that must be told apart from 1-3 distractors.

The target is a cup, mug or glass of random scale (0.9-1.1) and a random blue colour at a
random spot; 1-3 distractors stand around it: cup-like lookalikes in other colours, other
kinds (can, bottle, cube, ball, sponge), some in the target's colours. `pipelines.sim.clutter`
draws the scene and documents the held-out splits (`TaskConfig.split`).

The model holds a pool of every vessel and distractor body (static, like pour's target);
each episode scales, colours and places the ones it uses and parks the rest under the floor,
so one compiled model (and GL context) serves every scene. Only placed objects are listed
(`present_objects`) and render with their own instance ids. Success and reward count the
spheres in the TARGET only, as in pour; a sphere in a lookalike is counted in the term
`spheres_in_distractor_vessels` (and in `spheres_spilled`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from pipelines.sim import clutter
from pipelines.sim import scene as scene_lib
from pipelines.sim.objects import ObjectKind, get_kind
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.pour import PourTask, sphere_names
from pipelines.sim.scaling import BodyScaler
from pipelines.sim.scene import ObjectSpec, SceneXml
from pipelines.sim.task import Evaluation, register

PARK_Z = -1.5
"""Height of unused pool bodies: under the floor (z = -0.75), out of every camera's view."""


def _fmt(values: Any) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def vessel_geoms(
    name: str, kind: ObjectKind, rgba: tuple[float, ...], scale: float,
    dims: tuple[float, float] | None = None,
) -> str:
    """MJCF geoms of a vessel of `kind` scaled by `scale` about its body origin; `dims`
    (inner radius, half height) default to `clutter.VESSEL_DIMS`."""
    radius, half = (scale * d for d in (dims or clutter.VESSEL_DIMS[kind.name]))
    wall = scale * clutter.WALL
    geoms = scene_lib.cup_geoms(name, rgba, radius, half, thickness=wall)
    if kind.shape == "mug":  # a handle: an upright bar and two arms to the wall
        outer = radius + wall
        reach = scale * clutter.HANDLE
        bar = (scale * 0.004, scale * 0.006, 0.6 * half)
        arm = (reach / 2, scale * 0.006, scale * 0.004)
        parts = [(f"{name}_handle", (outer + reach - bar[0], 0.0, 0.0), bar)]
        parts += [(f"{name}_handle_arm{i}", (outer + reach / 2, 0.0, z), arm)
                  for i, z in enumerate((0.6 * half - arm[2], -0.6 * half + arm[2]))]
        geoms += "".join(
            f'\n<geom name="{n}" class="scene_obj" type="box" rgba="{_fmt(rgba)}" '
            f'size="{_fmt(size)}" pos="{_fmt(pos)}"/>' for n, pos, size in parts)
    return geoms


def rest_height(kind: ObjectKind, scale: float) -> float:
    """Height of the body origin of an upright object standing on the table, metres."""
    if clutter.is_vessel(kind):
        return scale * (clutter.VESSEL_DIMS[kind.name][1] + clutter.WALL) + 0.001
    return float(kind.size[0] if kind.shape == "sphere" else kind.size[-1]) + 0.001


@register
class PourHardTask(PourTask):
    """Pour the held cup's 12 spheres into the target vessel, ignoring the distractors."""

    name = "pour-hard"
    expert_offset = 0.045
    """Farther from the target's centre than pour's 0.035 m: over seeds 20-59 the expert's
    mean reward was 91.5 at 0.035, 98.5 at 0.045, 99.2 at 0.051 (at 0.035 the spheres
    overshoot the narrower glasses and mugs). Seeds 0-19 are bench/sim_bench.py's."""

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self.pool = clutter.pool()
        self._parked = {name: (0.3 * i, 0.0, PARK_Z) for i, (name, _) in enumerate(self.pool)}
        self.target: clutter.Placement | None = None
        self.distractors: tuple[clutter.Placement, ...] = ()
        self._scaler: BodyScaler | None = None

    # -- scene -------------------------------------------------------------------------
    def scene(self) -> SceneXml:
        return self._scene_with({})

    def _scene_with(self, placed: dict[str, clutter.Placement]) -> SceneXml:
        """The scene with `placed` bodies coloured, scaled and placed (the others parked)."""
        hand, spheres, sphere_specs = self._held_cup_and_spheres()
        world, objects = [], []
        for name, kind_name in self.pool:
            kind = get_kind(kind_name)
            p = placed.get(name)
            spec = ObjectSpec(name, kind, p.rgba if p else None)
            if clutter.is_vessel(kind):
                geoms = vessel_geoms(name, kind, spec.colour, p.scale if p else 1.0)
            else:
                geoms = scene_lib.object_geoms(spec)
            pos = (*p.xy, rest_height(kind, p.scale)) if p else self._parked[name]
            world.append(f'<body name="{name}" pos="{_fmt(pos)}">{geoms}</body>')
            objects.append(spec)
        held = ObjectSpec("held_cup", get_kind("cup"))
        return self._build_scene([*world, *spheres], hand, [held, *sphere_specs, *objects])

    def present_objects(self, scene: SceneXml) -> tuple[tuple[int, ObjectSpec], ...]:
        placed = self._placed()
        out = []
        for index, spec in enumerate(scene.objects):
            if spec.name in placed:
                out.append((index, dataclasses.replace(spec, rgba=placed[spec.name].rgba)))
            elif spec.name not in self._parked:
                out.append((index, spec))
        return tuple(out)

    def episode_scene(self, scene: SceneXml) -> SceneXml:
        return self._scene_with(self._placed())

    def _placed(self) -> dict[str, clutter.Placement]:
        items = ((self.target,) if self.target else ()) + self.distractors
        return {p.name: p for p in items}

    # -- episode -----------------------------------------------------------------------
    def _arrange_table(
        self, physics: PandaPhysics, rng: np.random.Generator, start: np.ndarray
    ) -> None:
        self.target, self.distractors = clutter.sample_layout(
            rng, self.config.split, self._target_xy, start[:2]
        )
        model = physics.model
        if self._scaler is None or self._scaler.model is not model:
            self._scaler = BodyScaler(model, tuple(name for name, _ in self.pool))
        placed = self._placed()
        for name, kind_name in self.pool:
            kind, p = get_kind(kind_name), placed.get(name)
            self._scaler.apply(name, kind.rgba if p is None else p.rgba, 1.0 if p is None else p.scale)
            pos = self._parked[name] if p is None else (*p.xy, rest_height(kind, p.scale))
            model.body(name).pos[:] = pos
        radius, half = clutter.VESSEL_DIMS[self.target.kind]
        self._target_body = self.target.name
        self._target_radius = radius * self.target.scale
        self._target_half_height = half * self.target.scale

    def _spheres_in_vessel(self, physics: PandaPhysics, p: clutter.Placement) -> np.ndarray:
        radius, half = (d * p.scale for d in clutter.VESSEL_DIMS[p.kind])
        pos = self.sphere_positions(physics)
        centre = physics.data.body(p.name).xpos
        radial = np.linalg.norm(pos[:, :2] - centre[:2], axis=1)
        height = pos[:, 2] - centre[2]
        return (radial < radius) & (height > -half) & (height < half + 0.01)

    def evaluate(self, physics: PandaPhysics) -> Evaluation:
        evaluation = super().evaluate(physics)
        wrong = np.zeros(len(sphere_names()), bool)
        for p in self.distractors:
            if clutter.is_vessel(get_kind(p.kind)):
                wrong |= self._spheres_in_vessel(physics, p)
        terms = {**evaluation.terms, "spheres_in_distractor_vessels": float(wrong.sum())}
        return dataclasses.replace(evaluation, terms=terms)

    def facts(self) -> dict[str, Any]:
        facts = super().facts()
        if self.target is None:
            return {**facts, "split": self.config.split}
        return {
            **facts,
            "split": self.config.split,
            "target": self.target.as_fact(),
            "target_kind": self.target.kind,
            "target_rgba": list(self.target.rgba),
            "distractor_kinds": [p.kind for p in self.distractors],
            "distractors": [p.as_fact() for p in self.distractors],
        }


__all__ = ["PourHardTask", "rest_height", "vessel_geoms"]
