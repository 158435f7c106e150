"""Task `pour` (study A's robot task): pour 12 spheres from a held cup into a target cup.

The Panda starts holding a cup (attached to its hand, fingers closed on it) with 12 free
spheres inside. A target cup stands at a random spot of a region of the table. Success:
at least one sphere ends inside the target cup. Reward: percentage of the 12 spheres
inside it. Both come from the simulation state, every step.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from pipelines.sim import scene as scene_lib
from pipelines.sim.objects import get_kind
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.scene import ObjectSpec, SceneXml
from pipelines.sim.task import Evaluation, Expert, PlannedExpert, Task, min_jerk, register

N_SPHERES = 12
HELD_INNER_RADIUS = 0.030
HELD_HALF_HEIGHT = 0.045
TARGET_INNER_RADIUS = 0.05
TARGET_HALF_HEIGHT = 0.035
TARGET_REGION = ((0.45, 0.62), (-0.18, 0.18))
"""(x range, y range) of the target cup's centre on the table, metres."""
START_REGION = ((0.40, 0.50), (-0.10, 0.10), (0.24, 0.32))
"""(x, y, z) ranges of the held cup's centre at the start."""
HOME_QPOS = np.array([0.05, 0.49, 0.45, -2.05, -1.3, -0.42, 2.6])
"""A pose holding the cup upright at about (0.5, 0, 0.25), hand pointing to -y."""
GRIPPER_ON_CUP = 2 * (HELD_INNER_RADIUS + 0.004)
TARGET_COLOUR = (0.25, 0.35, 0.85, 1.0)


def sphere_names() -> tuple[str, ...]:
    return tuple(f"sphere_{i:02d}" for i in range(N_SPHERES))


@register
class PourTask(Task):
    """Pour the held cup's 12 spheres into the target cup."""

    name = "pour"
    ik_site = "cup_frame"
    expert_offset = 0.035
    """Horizontal distance the expert keeps the held cup's centre from the target's, against
    the lip, metres."""

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self._target_xy = np.zeros(2)
        self._target_body = "target_cup"
        self._target_radius = TARGET_INNER_RADIUS
        """Inner radius of the target cup, metres (what counts as in it)."""
        self._target_half_height = TARGET_HALF_HEIGHT
        self._in_target = np.zeros(N_SPHERES, bool)
        self._in_held = np.ones(N_SPHERES, bool)

    # -- scene -------------------------------------------------------------------------
    def scene(self) -> SceneXml:
        cup = get_kind("cup")
        hand, spheres, sphere_specs = self._held_cup_and_spheres()
        target = scene_lib.cup_geoms(
            "target_cup", TARGET_COLOUR, TARGET_INNER_RADIUS, TARGET_HALF_HEIGHT
        )
        world = [
            f'<body name="target_cup" pos="0.55 0 {TARGET_HALF_HEIGHT + 0.004}">{target}</body>',
            *spheres,
        ]
        objects = [ObjectSpec("held_cup", cup), ObjectSpec("target_cup", cup, TARGET_COLOUR)]
        return self._build_scene(world, hand, [*objects, *sphere_specs])

    @staticmethod
    def _held_cup_and_spheres() -> tuple[str, list[str], list[ObjectSpec]]:
        """The held cup (a hand body), the sphere bodies and the spheres' instances."""
        cup = get_kind("cup")
        held = scene_lib.cup_geoms("held_cup", cup.rgba, HELD_INNER_RADIUS, HELD_HALF_HEIGHT)
        hand = (
            '<body name="held_cup" pos="0 0 0.225" zaxis="0.7071068 -0.7071068 0">'
            f'<inertial pos="0 0 0" mass="{cup.mass}" diaginertia="1e-4 1e-4 1e-4"/>'
            f'{held}<site name="cup_frame" size="0.004" group="5"/>'
            f'<site name="cup_lip" pos="{HELD_INNER_RADIUS} 0 {HELD_HALF_HEIGHT}" size="0.003" group="5"/>'
            "</body>"
        )
        bodies, specs = [], []
        for name in sphere_names():
            spec = ObjectSpec(name, get_kind("sphere"))
            bodies.append(
                f'<body name="{name}" pos="0 0 -0.5"><freejoint/>{scene_lib.object_geoms(spec)}</body>'
            )
            specs.append(spec)
        return hand, bodies, specs

    # -- episode -----------------------------------------------------------------------
    def initialize_episode(self, physics: PandaPhysics, rng: np.random.Generator) -> None:
        model, data = physics.model, physics.data
        ik = self._solver(model)
        (x0, x1), (y0, y1) = TARGET_REGION
        self._target_xy = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        # Initial joints: IK for a random upright cup pose around the home pose.
        _, R_home = ik.site_pose(HOME_QPOS)
        yaw = rng.uniform(-0.25, 0.25)
        c, s = np.cos(yaw), np.sin(yaw)
        R_start = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R_home
        start = np.array([rng.uniform(*r) for r in START_REGION])
        q0, _ = ik.solve(HOME_QPOS, start, R_start, iterations=120)
        q0 = q0 + rng.normal(0.0, 0.01, 7)  # joint-level jitter on top of the pose
        physics.set_joint_pos(q0, gripper=GRIPPER_ON_CUP)
        physics.set_command(q0, GRIPPER_ON_CUP)
        self._arrange_table(physics, rng, start)
        mujoco.mj_forward(model, data)
        # Spheres in three layers of four inside the held cup.
        cup_pos, cup_mat = physics.site_pose("cup_frame")
        offsets = 0.0105 * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]])
        floor = -HELD_HALF_HEIGHT + 0.002 + 0.0095
        for i, name in enumerate(sphere_names()):
            layer, slot = divmod(i, 4)
            local = np.array(
                [*(offsets[slot] + rng.uniform(-0.001, 0.001, 2)), floor + 0.0195 * layer]
            )
            joint = model.joint(model.body(name).jntadr[0])
            adr = joint.qposadr[0]
            data.qpos[adr : adr + 3] = cup_pos + cup_mat @ local
            data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
            data.qvel[joint.dofadr[0] : joint.dofadr[0] + 6] = 0.0
        mujoco.mj_forward(model, data)
        for _ in range(int(0.4 / model.opt.timestep)):  # let the spheres settle
            mujoco.mj_step(model, data)
        self._in_target = self._spheres_in_target(physics)
        self._in_held = self._spheres_in_held(physics)

    def _arrange_table(
        self, physics: PandaPhysics, rng: np.random.Generator, start: np.ndarray
    ) -> None:
        """Places what stands on the table (here the target cup at `_target_xy`); `start`
        is the held cup's start position. Draws nothing from `rng` here."""
        physics.model.body(self._target_body).pos[:2] = self._target_xy

    def sphere_positions(self, physics: PandaPhysics) -> np.ndarray:
        """(12, 3) sphere centres in the world frame."""
        return np.stack([physics.data.body(n).xpos for n in sphere_names()])

    def _spheres_in_target(self, physics: PandaPhysics) -> np.ndarray:
        pos = self.sphere_positions(physics)
        centre = physics.data.body(self._target_body).xpos
        radial = np.linalg.norm(pos[:, :2] - centre[:2], axis=1)
        height = pos[:, 2] - centre[2]
        return (
            (radial < self._target_radius)
            & (height > -self._target_half_height)
            & (height < self._target_half_height + 0.01)
        )

    def _spheres_in_held(self, physics: PandaPhysics) -> np.ndarray:
        pos = self.sphere_positions(physics)
        cup_pos, cup_mat = physics.site_pose("cup_frame")
        local = (pos - cup_pos) @ cup_mat  # (12, 3) in the cup frame
        return (np.linalg.norm(local[:, :2], axis=1) < HELD_INNER_RADIUS + 0.002) & (
            np.abs(local[:, 2]) < HELD_HALF_HEIGHT + 0.002
        )

    def evaluate(self, physics: PandaPhysics) -> Evaluation:
        in_target = self._spheres_in_target(physics)
        in_held = self._spheres_in_held(physics)
        names = sphere_names()
        events = [
            f"sphere_in_target:{names[i]}" for i in np.flatnonzero(in_target & ~self._in_target)
        ]
        events += [
            f"sphere_out_of_target:{names[i]}" for i in np.flatnonzero(~in_target & self._in_target)
        ]
        events += [f"sphere_left_cup:{names[i]}" for i in np.flatnonzero(~in_held & self._in_held)]
        self._in_target, self._in_held = in_target, in_held
        n_target = int(in_target.sum())
        n_held = int(in_held.sum())
        reward = 100.0 * n_target / N_SPHERES
        terms = {
            "spheres_in_target": float(n_target),
            "spheres_in_held_cup": float(n_held),
            "spheres_spilled": float(N_SPHERES - n_target - n_held),
        }
        return Evaluation(reward=reward, success=n_target >= 1, terms=terms, events=tuple(events))

    def facts(self) -> dict[str, Any]:
        return {"target_cup_xy": [float(v) for v in self._target_xy], "n_spheres": N_SPHERES}

    # -- expert ------------------------------------------------------------------------
    def make_expert(self, physics: PandaPhysics, rng: np.random.Generator) -> Expert:
        return PourExpert.plan(self, physics, rng)


class PourExpert(PlannedExpert):
    """Carries the cup upright above the target, tilts the wrist to pour, then rights it.

    The tilt rotates joint 7 (the hand's approach axis, which passes through the cup), in
    whichever direction stays inside the joint limits; the cup is placed so that its lip
    swings over the target cup's opening.
    """

    TILT = 2.3
    """Wrist rotation at full pour, rad."""
    CLEARANCE = 0.045
    """Height of the held cup's bottom above the target rim before tilting."""

    @classmethod
    def plan(cls, task: PourTask, physics: PandaPhysics, rng: np.random.Generator) -> PourExpert:
        hz = task.config.control_hz
        ik = task._solver(physics.model)
        q_now = physics.joint_pos()
        start, R_cup = ik.site_pose(q_now)
        low, high = ik.physics.joint_limits()
        sign = -1.0 if q_now[6] + cls.TILT > high[6] else 1.0
        # Which way does the lip swing when the wrist tilts? Probe the kinematics.
        q_probe = q_now.copy()
        q_probe[6] += sign * 0.6
        ik.site_pose(q_now)
        lip0 = ik.data.site("cup_lip").xpos.copy()
        ik.site_pose(q_probe)
        swing = ik.data.site("cup_lip").xpos[:2] - lip0[:2]
        swing /= max(np.linalg.norm(swing), 1e-9)
        target = physics.data.body(task._target_body).xpos
        rim = target[2] + task._target_half_height
        offset = task.expert_offset
        jitter = rng.uniform(-0.005, 0.005, 2)
        goal = np.array(
            [*(target[:2] - offset * swing + jitter), rim + cls.CLEARANCE + HELD_HALF_HEIGHT]
        )

        n_wait, n_move, n_tilt, n_hold, n_back = (
            int(round(s * hz)) for s in (0.3, 3.5, 2.2, 1.8, 1.2)
        )
        plan = [np.repeat(q_now[None], max(n_wait, 1), axis=0)]
        q = q_now.copy()
        moves = []
        for w in min_jerk(max(n_move, 1)):
            q, _ = ik.solve(q, start + w * (goal - start), R_cup, iterations=30)
            moves.append(q)
        plan.append(np.array(moves))
        q_pre = q.copy()
        tilt = np.repeat(q_pre[None], max(n_tilt, 1), axis=0)
        tilt[:, 6] += sign * cls.TILT * min_jerk(max(n_tilt, 1))
        plan.append(tilt)
        plan.append(np.repeat(tilt[-1:], max(n_hold, 1), axis=0))
        back = np.repeat(q_pre[None], max(n_back, 1), axis=0)
        back[:, 6] = tilt[-1, 6] + (q_pre[6] - tilt[-1, 6]) * min_jerk(max(n_back, 1))
        plan.append(back)
        full = np.concatenate(plan)
        total = task.config.max_steps
        if len(full) < total:
            full = np.concatenate([full, np.repeat(full[-1:], total - len(full), axis=0)])
        return cls(np.clip(full[:total], low, high), GRIPPER_ON_CUP)
