"""Task `act` (study A's action videos): the Panda acts on one object, and its outcome shows
what the object affords.

The hand carries a probe tool (a 7 mm capsule between the closed fingers). Each episode
draws a scene (`pipelines.sim.act_scenes`: 1-3 objects of random kind, colour, scale, pose)
and one action on one object, the acted-on one:

- **push**: the tool slides through the object's centre along a random heading. A ball,
  or a can or bottle lying on its side across the heading, rolls on after the tool has
  left it (`travel_after_release`, from the event `release:<name>`; event `rolled:<name>`);
  the others slide and stop with it.
- **poke**: the tool is lowered onto the object's centre, 2.5 cm below its top. It stops on
  a rigid top, sinks into a squeezable object (`sink_depth`, event `squeezed:<name>`: the
  tool's contacts with squeezable kinds are soft, solref 0.05 s), and enters an open vessel
  or the open box (event `inside:<name>`).

Rollable, squeezable and containment are thus shown physically (containment only for open
vessels and the open box; a closed bottle or can carries it by appearance alone). Foldable
and tearable are carried by appearance only: paper and towel are thin rigid boxes (MuJoCo's
flex bodies could fold a cloth; tearing is not simulated).

Success: push, the object moved at least 3 cm; poke, the tool touched it or entered it.
Either way the object stays on the table.

Split "observe" replaces the action by **hover**: the tool passes over the acted-on object,
holds, then over each other object, HOVER_CLEARANCE above the tallest object's top (never
below HOVER_MIN_Z), and leaves. Success: the robot touched no object (episodes without
object interaction, for pretraining an encoder; `largest_displacement` shows that objects
only settled).

The model holds every kind as a free body; each episode scales, colours and places those it
uses and parks the rest on the floor behind the
robot, out of every camera's view (`pipelines.sim.scaling`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import mujoco
import numpy as np

from pipelines.sim import act_scenes as scenes
from pipelines.sim import scene as scene_lib
from pipelines.sim.ik import cartesian_path
from pipelines.sim.objects import get_kind
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.pour_hard import vessel_geoms
from pipelines.sim.push import DOWN_SEED, R_DOWN
from pipelines.sim.scaling import BodyScaler
from pipelines.sim.scene import ObjectSpec, SceneXml
from pipelines.sim.task import Evaluation, Expert, PlannedExpert, Task, register
from recorder.records import FIRST_OBJECT_ID

TOOL_RADIUS = 0.007
TOOL_TIP = 0.307
"""Distance of the tool's tip from the hand frame along its axis, metres (fingertips: 0.262)."""
START = np.array([0.32, 0.0, 0.42])
"""Tool-tip position of the start pose (out of the close camera's view of the table)."""
PARK = np.array([0.25, 0.0, 0.45])
SOFT_SOLREF = "0.05 1"
"""Contact softness of the tool against squeezable kinds (time constant, damping ratio)."""
RIGID_SOLREF = "0.005 1"
"""That of every other contact of scene objects (`scene_obj`)."""
PUSH_DISTANCE = 0.03
SQUEEZE_DEPTH = 0.004
ROLL_DISTANCE = 0.02
STROKE_END_RISE = 0.008
"""Rise of the tool tip in one control step (m) that ends a lowered tool's stroke."""
PUSH_SPEED = 0.15
POKE_DEPTH = 0.025
HOVER_CLEARANCE = 0.05
HOVER_MIN_Z = 0.10
"""Hover: tool-tip height above the tallest object's top, and its least height (m)."""


def _fmt(values: Any) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _open_box_geoms(name: str, rgba: tuple[float, ...], size: tuple[float, ...], scale: float) -> str:
    """An open-topped box of outer half-sizes `size` (cardboard: density 300)."""
    hx, hy, hz = (scale * s for s in size)
    t = scale * scenes.WALL / 2
    parts = [("bottom", (0, 0, -hz + t), (hx, hy, t)),
             ("wall0", (hx - t, 0, 0), (t, hy, hz)), ("wall1", (-hx + t, 0, 0), (t, hy, hz)),
             ("wall2", (0, hy - t, 0), (hx, t, hz)), ("wall3", (0, -hy + t, 0), (hx, t, hz))]
    return "".join(
        f'<geom name="{name}_{n}" class="scene_obj" type="box" density="300" rgba="{_fmt(rgba)}" '
        f'size="{_fmt(sz)}" pos="{_fmt(pos)}"/>' for n, pos, sz in parts)


def object_body_geoms(name: str, kind_name: str, rgba: tuple[float, ...], scale: float) -> str:
    """MJCF geoms of a pool body of `kind_name` at `scale`."""
    kind = get_kind(kind_name)
    if kind_name in scenes.VESSELS:
        return vessel_geoms(name, kind, rgba, scale, dims=kind.size[:2])  # type: ignore[arg-type]
    if kind_name == "box":
        return _open_box_geoms(name, rgba, kind.size, scale)
    scaled = dataclasses.replace(kind, size=tuple(scale * s for s in kind.size),
                                 mass=kind.mass * scale**3)
    geoms = scene_lib.object_geoms(ObjectSpec(name, scaled, tuple(rgba)), touches_robot=True)  # type: ignore[arg-type]
    if kind.affordances[1]:  # rollable: rolling friction (condim 6) so a roll comes to rest
        geoms = geoms.replace("/>", ' condim="6" friction="0.6 0.005 0.0005"/>', 1)
        geoms = re.sub(r' condim="3"| priority="1"| friction="0\.[46] 0\.005 0\.0001"', "", geoms)
    return geoms


@register
class ActTask(Task):
    """Push or poke one object; its motion, the tool's sinking or entering show affordances."""

    name = "act"
    ik_site = "tool_tip"

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self.pool = tuple((scenes.body_name(k), k) for k in scenes.ACT_KINDS)
        self._parked = {name: (-1.2, -1.65 + 0.3 * i) for i, (name, _) in enumerate(self.pool)}
        self.layout: scenes.Layout | None = None
        self._scaler: BodyScaler | None = None
        self._reset_tracking()

    def _reset_tracking(self) -> None:
        self.start_xy = np.zeros(2)
        self.touched = False
        self.entered = False
        self.sink_depth = 0.0
        self.travel_after_release = 0.0
        self._lowered = False
        self._last_tip = np.zeros(3)
        self._release_xy: np.ndarray | None = None
        self._rolled = False
        self._squeezed = False
        self.touched_any = False
        self._start_all: dict[str, np.ndarray] = {}

    # -- scene -------------------------------------------------------------------------
    def scene(self) -> SceneXml:
        return self._scene_with({})

    def _scene_with(self, placed: dict[str, scenes.Placement]) -> SceneXml:
        world, objects = [], []
        for name, kind_name in self.pool:
            kind, p = get_kind(kind_name), placed.get(name)
            rgba, scale = (p.rgba, p.scale) if p else (kind.rgba, 1.0)
            x, y = p.xy if p else self._parked[name]
            z = scenes.half_height(kind, scale) + (0.002 if p else -0.748)
            quat = scenes.rest_quat(kind, p.yaw if p else 0.0)
            world.append(f'<body name="{name}" pos="{_fmt((x, y, z))}" quat="{_fmt(quat)}"><freejoint/>'
                         f"{object_body_geoms(name, kind_name, rgba, scale)}</body>")
            objects.append(ObjectSpec(name, kind, p.rgba if p else None))
        hand = (f'<geom name="probe_tool" type="capsule" group="2" rgba="0.15 0.15 0.18 1" mass="0.01" '
                f'contype="4" conaffinity="4" size="{TOOL_RADIUS}" fromto="0 0 0.24 0 0 {TOOL_TIP - TOOL_RADIUS}"/>'
                f'<site name="tool_tip" pos="0 0 {TOOL_TIP}" size="0.004" group="5"/>')
        xml = self._build_scene(world, hand, objects)
        return dataclasses.replace(xml, xml=xml.xml.replace("  <actuator>", self._pairs(world) + "\n  <actuator>", 1))

    def _pairs(self, world: list[str]) -> str:
        """Explicit contacts of the tool (its contype meets nothing by default): the table,
        and every pool geom (soft against squeezable kinds)."""
        pairs = ['<pair geom1="probe_tool" geom2="table"/>']
        for (name, kind_name), body in zip(self.pool, world, strict=True):
            soft = f' solref="{SOFT_SOLREF if get_kind(kind_name).affordances[2] else RIGID_SOLREF}"'
            for geom in re.findall(rf'<geom name="({name}_[^"]+)"', body):
                pairs.append(f'<pair geom1="probe_tool" geom2="{geom}" condim="3"{soft}/>')
        return "  <contact>\n    " + "\n    ".join(pairs) + "\n  </contact>"

    def present_objects(self, scene: SceneXml) -> tuple[tuple[int, ObjectSpec], ...]:
        placed = self._placed()
        return tuple((i, dataclasses.replace(spec, rgba=placed[spec.name].rgba))
                     for i, spec in enumerate(scene.objects) if spec.name in placed)

    def episode_scene(self, scene: SceneXml) -> SceneXml:
        return self._scene_with(self._placed())

    def _placed(self) -> dict[str, scenes.Placement]:
        if self.layout is None:
            return {}
        return {p.name: p for p in (self.layout.target, *self.layout.others)}

    # -- episode -----------------------------------------------------------------------
    def initialize_episode(self, physics: PandaPhysics, rng: np.random.Generator) -> None:
        model, data = physics.model, physics.data
        self.layout = scenes.sample_layout(rng, self.config.split)
        if self._scaler is None or self._scaler.model is not model:
            self._scaler = BodyScaler(model, tuple(name for name, _ in self.pool))
        placed = self._placed()
        for name, kind_name in self.pool:
            kind, p = get_kind(kind_name), placed.get(name)
            self._scaler.apply(name, p.rgba if p else kind.rgba, p.scale if p else 1.0)
        mujoco.mj_setConst(model, data)
        for name, kind_name in self.pool:
            kind, p = get_kind(kind_name), placed.get(name)
            scale = p.scale if p else 1.0
            x, y = p.xy if p else self._parked[name]
            z = scenes.half_height(kind, scale) + (0.002 if p else -0.748)
            physics.set_free_body_pose(name, (x, y, z), scenes.rest_quat(kind, p.yaw if p else 0.0))
        q_home, _ = self._solver(model).solve(DOWN_SEED, START, R_DOWN, iterations=200)
        q0 = q_home + rng.normal(0.0, 0.03, 7)
        physics.set_joint_pos(q0, gripper=0.0)
        physics.set_command(q0, 0.0)
        mujoco.mj_forward(model, data)
        for _ in range(int(0.3 / model.opt.timestep)):
            mujoco.mj_step(model, data)
        self._reset_tracking()
        self.start_xy = self.target_position(physics)[:2].copy()
        self._start_all = {name: data.body(name).xpos[:2].copy() for name in self._placed()}
        self._last_tip = data.site("tool_tip").xpos.copy()

    def target_position(self, physics: PandaPhysics) -> np.ndarray:
        assert self.layout is not None
        return physics.data.body(self.layout.target.name).xpos.copy()

    def target_top(self) -> float:
        """Height of the acted-on object's top at rest, metres."""
        assert self.layout is not None
        t = self.layout.target
        return 2 * scenes.half_height(get_kind(t.kind), t.scale)

    def _tool_contacts(self, physics: PandaPhysics) -> tuple[bool, float]:
        """(whether the robot touches the target, deepest tool penetration into it)."""
        model, data = physics.model, physics.data
        body = model.body(self.layout.target.name).id  # type: ignore[union-attr]
        tool = model.geom("probe_tool").id
        touching, depth = False, 0.0
        for c in data.contact[: data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if body not in (model.geom_bodyid[g1], model.geom_bodyid[g2]):
                continue
            other = g2 if model.geom_bodyid[g1] == body else g1
            if other == tool:
                touching, depth = True, max(depth, -float(c.dist))
            elif model.geom_bodyid[other] != 0 and self._is_robot(model, int(model.geom_bodyid[other])):
                touching = True
        return touching, depth

    @staticmethod
    def _is_robot(model: mujoco.MjModel, body: int) -> bool:
        return model.body(body).name.startswith("panda0_")

    def _robot_touches_an_object(self, physics: PandaPhysics) -> bool:
        model, data = physics.model, physics.data
        placed = {model.body(name).id for name in self._placed()}
        for c in data.contact[: data.ncon]:
            b1, b2 = int(model.geom_bodyid[int(c.geom1)]), int(model.geom_bodyid[int(c.geom2)])
            if (b1 in placed and self._is_robot(model, b2)) or (b2 in placed and self._is_robot(model, b1)):
                return True
        return False

    def _hover_evaluation(self, physics: PandaPhysics, pos: np.ndarray) -> Evaluation:
        self.touched_any |= self._robot_touches_an_object(physics)
        moved = max(float(np.linalg.norm(physics.data.body(name).xpos[:2] - xy)) for name, xy in self._start_all.items())
        success = not self.touched_any and bool(pos[2] > 0.0)
        terms = {"touched": float(self.touched_any), "largest_displacement": moved}
        return Evaluation(reward=100.0 * success, success=success, terms=terms)

    def _inside(self, physics: PandaPhysics) -> bool:
        t = self.layout.target  # type: ignore[union-attr]
        if t.kind not in (*scenes.VESSELS, "box"):
            return False
        kind = get_kind(t.kind)
        inner = t.scale * (kind.size[0] if t.kind in scenes.VESSELS else min(kind.size[:2]) - scenes.WALL)
        tip = physics.data.site("tool_tip").xpos
        centre = self.target_position(physics)
        rim = centre[2] + scenes.half_height(kind, t.scale)
        return bool(np.linalg.norm(tip[:2] - centre[:2]) < inner and tip[2] < rim - 0.005)

    def evaluate(self, physics: PandaPhysics) -> Evaluation:
        if self.layout is None:
            return Evaluation(reward=0.0, success=False, terms={})
        t = self.layout.target
        pos = self.target_position(physics)
        if self.layout.action == scenes.HOVER:
            return self._hover_evaluation(physics, pos)
        touching, depth = self._tool_contacts(physics)
        events: list[str] = []
        if touching and not self.touched:
            events.append(f"touch:{t.name}")
        self.touched |= touching
        # The stroke ends when the tool, lowered below the object's top and having touched
        # or moved it, starts to rise (after a push's slide, after a poke's hold): from
        # then on the object moves on its own (it rolls on, or it rests).
        tip = physics.data.site("tool_tip").xpos.copy()
        rising = float(tip[2] - self._last_tip[2]) > STROKE_END_RISE
        self._last_tip = tip
        self._lowered |= tip[2] < self.target_top()
        moved = self.touched or np.linalg.norm(pos[:2] - self.start_xy) > 0.01
        if self._lowered and moved and self._release_xy is None and rising:
            events.append(f"release:{t.name}")
            self._release_xy = pos[:2].copy()
        if self._release_xy is not None:
            self.travel_after_release = max(self.travel_after_release,
                                            float(np.linalg.norm(pos[:2] - self._release_xy)))
        if self.travel_after_release > ROLL_DISTANCE and not self._rolled:
            self._rolled = True
            events.append(f"rolled:{t.name}")
        self.sink_depth = max(self.sink_depth, depth)
        if self.sink_depth > SQUEEZE_DEPTH and not self._squeezed:
            self._squeezed = True
            events.append(f"squeezed:{t.name}")
        if not self.entered and self._inside(physics):
            self.entered = True
            events.append(f"inside:{t.name}")
        displacement = float(np.linalg.norm(pos[:2] - self.start_xy))
        on_table = bool(pos[2] > 0.0)
        if self.layout.action == "push":
            progress = min(displacement / PUSH_DISTANCE, 1.0)
        else:
            progress = float(self.touched or self.entered)
        success = on_table and progress >= 1.0
        terms = {"displacement": displacement, "travel_after_release": self.travel_after_release,
                 "sink_depth": self.sink_depth, "touched": float(self.touched),
                 "entered": float(self.entered), "on_table": float(on_table)}
        return Evaluation(reward=100.0 * progress * on_table, success=success, terms=terms,
                          events=tuple(events))

    def facts(self) -> dict[str, Any]:
        if self.layout is None:
            return {"split": self.config.split}
        t = self.layout.target
        index = [name for name, _ in self.pool].index(t.name)
        return {
            "split": self.config.split,
            "action": self.layout.action,
            "direction": self.layout.direction,
            "target": t.as_fact(),
            "target_kind": t.kind,
            "target_instance_id": FIRST_OBJECT_ID + index,
            "target_affordances": list(get_kind(t.kind).affordances),
            "others": [p.as_fact() for p in self.layout.others],
        }

    def make_expert(self, physics: PandaPhysics, rng: np.random.Generator) -> Expert:
        return plan_expert(self, physics)


def plan_expert(task: ActTask, physics: PandaPhysics) -> PlannedExpert:
    """The scripted action: approach, push, poke or hover, retreat to PARK, hold (planned once)."""
    assert task.layout is not None
    layout, ik = task.layout, task._solver(physics.model)
    t = layout.target
    kind = get_kind(t.kind)
    centre = task.target_position(physics)
    top = task.target_top()
    safe = top + 0.07
    if layout.action == scenes.HOVER:
        tallest = max(2 * scenes.half_height(get_kind(p.kind), p.scale) for p in (t, *layout.others))
        z = max(tallest + HOVER_CLEARANCE, HOVER_MIN_Z)
        path = [(np.array([*centre[:2], z]), 1.2), (np.array([*centre[:2], z]), 0.6)]
        path += [(np.array([*p.xy, z]), 1.0) for p in layout.others]
    elif layout.action == "push":
        heading = np.array([math.cos(layout.direction), math.sin(layout.direction)])
        a = centre[:2] - heading * (scenes.footprint(kind, t.scale) + 0.025)
        b = centre[:2] + heading * 0.07
        z = float(np.clip(0.5 * top, 0.004, 0.045))
        path = [(np.array([*a, safe]), 1.2), (np.array([*a, z]), 0.8),
                (np.array([*b, z]), float(np.linalg.norm(b - a)) / PUSH_SPEED),
                (np.array([*b, safe]), 0.6)]
    else:
        low = max(top - POKE_DEPTH, 0.002)
        path = [(np.array([*centre[:2], safe]), 1.2), (np.array([*centre[:2], low]), 1.0),
                (np.array([*centre[:2], low]), 0.6), (np.array([*centre[:2], safe]), 0.6)]
    path.append((PARK, 1.2))
    q = physics.joint_pos()
    tip = physics.site_pose("tool_tip")[0]
    plan = cartesian_path(ik, q, tip, path, task.config.control_hz, R_DOWN)
    hold = max(task.config.max_steps - len(plan), 1)
    return PlannedExpert(np.concatenate([plan, np.repeat(plan[-1:], hold, axis=0)]), 0.0)


__all__ = ["ActTask", "object_body_geoms", "plan_expert"]
