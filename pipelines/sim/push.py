"""Task `push` (study B): push 1 to 3 objects (cube, can, bottle) to a goal arrangement.

Each object has a random start and goal position on the table. A macro action pushes
from table point A to point B: the Panda, fingers closed and pointing down, goes above A,
descends, slides to B and lifts. Score per object: exp(-ln(4) d / 0.10) of its distance d
(m) to its goal (0.25 at 10 cm); the episode score is the mean over objects and the
reward is 100 x score. Success: final score >= 0.5.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from pipelines.sim import scene as scene_lib
from pipelines.sim.ik import cartesian_path
from pipelines.sim.objects import ObjectKind, get_kind
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.scene import ObjectSpec, SceneXml
from pipelines.sim.task import CHUNK, ActionChunk, Evaluation, Expert, Task, register

KIND_NAMES = ("cube", "can", "bottle")
REGION = ((0.38, 0.64), (-0.20, 0.20))
"""(x range, y range) of object starts and goals, metres."""
MIN_SEPARATION = 0.11
DOWN_SEED = np.array([0.0, 0.2, 0.0, -2.2, 0.0, 1.0, 0.785])
"""IK seed for the hand pointing down over the table."""
R_DOWN = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Fingertip frame pointing straight down (approach = -Z world)."""
HOVER = np.array([0.5, 0.0, 0.20])
"""Fingertip position of the start pose."""
PARK = np.array([0.2, 0.0, 0.5])
"""Fingertip position once every object is at its goal: outside the top camera's view (at
HOVER the hand hides objects near the table centre; over the last-pushed object it hid that
one, and the goal comparison with it)."""
ARM_AWAY = np.array([2.8, -0.5, 0.0, -2.5, 0.0, 2.0, 0.785])
"""Arm joints of a goal image: swung behind the base, outside the top camera's view."""
SCORE_LENGTH = 0.10
SUCCESS_SCORE = 0.5


def score(distance: np.ndarray) -> np.ndarray:
    """Per-object score exp(-ln 4 * d / 0.10) of distances d (m) to goal."""
    return np.exp(-math.log(4.0) * np.asarray(distance) / SCORE_LENGTH)


def _half_height(kind: ObjectKind) -> float:
    """Height of the centre of an upright object above the table, metres."""
    return float(kind.size[0] if kind.shape == "sphere" else kind.size[-1])


def _footprint(kind_name: str) -> float:
    kind = get_kind(kind_name)
    return float(kind.size[0]) if kind.shape != "box" else float(np.hypot(*kind.size[:2]))


@register
class PushTask(Task):
    """Push every object to its goal position."""

    name = "push"
    ik_site = "fingertip"

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self.kinds = KIND_NAMES[: config.n_objects]
        self.names = tuple(f"{kind}_{i}" for i, kind in enumerate(self.kinds))
        self.goals = np.zeros((len(self.names), 2))
        self.starts = np.zeros((len(self.names), 2))
        self._last_score = np.zeros(len(self.names))

    def scene(self) -> SceneXml:
        bodies, objects = [], []
        for name, kind_name in zip(self.names, self.kinds, strict=True):
            spec = ObjectSpec(name, get_kind(kind_name))
            height = _half_height(spec.kind)
            bodies.append(
                f'<body name="{name}" pos="0.5 0 {height:.4f}"><freejoint/>{scene_lib.object_geoms(spec, touches_robot=True)}</body>'
            )
            objects.append(spec)
        hand = '<site name="fingertip" pos="0 0 0.262" size="0.004" group="5"/>'
        return self._build_scene(bodies, hand, objects)

    def _sample_layout(
        self, rng: np.random.Generator, avoid: np.ndarray | None = None
    ) -> np.ndarray:
        (x0, x1), (y0, y1) = REGION
        for _ in range(1000):
            pts = np.stack([rng.uniform([x0, y0], [x1, y1]) for _ in self.names])
            dists = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts))
            if np.all(dists > MIN_SEPARATION) and (
                avoid is None or np.all(np.linalg.norm(pts - avoid, axis=1) > 0.08)
            ):
                return pts
        raise RuntimeError("could not place the push objects")  # pragma: no cover

    def initialize_episode(self, physics: PandaPhysics, rng: np.random.Generator) -> None:
        model, data = physics.model, physics.data
        self.starts = self._sample_layout(rng)
        self.goals = self._sample_layout(rng, avoid=self.starts)
        for name, xy in zip(self.names, self.starts, strict=True):
            self._place(physics, name, xy, rng.uniform(-np.pi, np.pi))
        q_home, _ = self._solver(model).solve(DOWN_SEED, HOVER, R_DOWN, iterations=200)
        q0 = q_home + rng.normal(0.0, 0.05, 7)
        physics.set_joint_pos(q0, gripper=0.0)
        physics.set_command(q0, 0.0)
        mujoco.mj_forward(model, data)
        for _ in range(int(0.2 / model.opt.timestep)):
            mujoco.mj_step(model, data)
        self._last_score = self._scores(physics)

    def _place(self, physics: PandaPhysics, name: str, xy: np.ndarray, yaw: float) -> None:
        height = _half_height(get_kind(name.rsplit("_", 1)[0]))
        physics.set_free_body_pose(name, (xy[0], xy[1], height + 0.001),
                                   (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))

    def object_positions(self, physics: PandaPhysics) -> np.ndarray:
        """(n, 3) object centres in the world frame."""
        return np.stack([physics.data.body(n).xpos for n in self.names])

    def _scores(self, physics: PandaPhysics) -> np.ndarray:
        dist = np.linalg.norm(self.object_positions(physics)[:, :2] - self.goals, axis=1)
        return score(dist)

    def evaluate(self, physics: PandaPhysics) -> Evaluation:
        scores = self._scores(physics)
        dist = np.linalg.norm(self.object_positions(physics)[:, :2] - self.goals, axis=1)
        events = tuple(
            f"object_at_goal:{self.names[i]}"
            for i in np.flatnonzero((scores >= 0.8) & (self._last_score < 0.8))
        )
        self._last_score = scores
        terms = {f"score:{n}": float(s) for n, s in zip(self.names, scores, strict=True)}
        terms.update({f"distance:{n}": float(d) for n, d in zip(self.names, dist, strict=True)})
        mean = float(scores.mean())
        return Evaluation(
            reward=100.0 * mean, success=mean >= SUCCESS_SCORE, terms=terms, events=events
        )

    def facts(self) -> dict[str, Any]:
        return {
            "objects": list(self.names),
            "start_xy": self.starts.round(5).tolist(),
            "goal_xy": self.goals.round(5).tolist(),
        }

    def set_goal_state(self, physics: PandaPhysics) -> None:
        """Moves every object to its goal (for rendering the goal image)."""
        for name, xy in zip(self.names, self.goals, strict=True):
            self._place(physics, name, xy, 0.0)
        mujoco.mj_forward(physics.model, physics.data)

    def make_expert(self, physics: PandaPhysics, rng: np.random.Generator) -> Expert:
        return PushExpert.plan(self, physics)


class PushExpert(Expert):
    """Closed-loop macro pushes: whenever one push ends, plan the next from the current state.

    The next object is the one whose straight push path (A to B) keeps the most clearance
    from the other objects, among those still more than 2 cm from their goal. Each macro
    action is a Cartesian path (above A, down, slide to B, up) turned into joint targets
    with IK, one per control step.

    Each push is announced as the step's event `push:<object>:-:<path length>:<ax>,<ay>:<bx>,<by>`
    (`pipelines.latent_controllers.parse_push` reads it). When no object is left to push, the arm retreats to `PARK`, out of the top camera's
    view, and stays there.

    Attributes:
        macro_actions: The (A, B) table points of each push so far, metres.
    """

    SAFE_Z = 0.17
    """Transit height of the fingertips: above the tallest object (the 11 cm bottle)."""
    PUSH_Z = 0.022
    SPEED = 0.12
    """Sliding speed, m/s."""
    DONE_DISTANCE = 0.02

    def __init__(self, task: PushTask, physics: PandaPhysics) -> None:
        self.task = task
        self.hz = task.config.control_hz
        self.ik = task._solver(physics.model)
        self.macro_actions: list[tuple[np.ndarray, np.ndarray]] = []
        self._queue = np.zeros((0, 7))
        self._parked = False
        self._object = -1
        self._last = physics.joint_pos()
        self._tip, _ = self.ik.site_pose(self._last)

    @classmethod
    def plan(cls, task: PushTask, physics: PandaPhysics) -> PushExpert:
        return cls(task, physics)

    def _next_push(self, physics: PandaPhysics) -> tuple[np.ndarray, np.ndarray] | None:
        task = self.task
        positions = task.object_positions(physics)[:, :2]
        best, best_clearance = None, -np.inf
        for i in range(len(task.names)):
            start, goal = positions[i], task.goals[i]
            delta = goal - start
            length = float(np.linalg.norm(delta))
            if length < self.DONE_DISTANCE:
                continue
            direction = delta / length
            radius = _footprint(task.kinds[i])
            a = start - direction * (radius + 0.035)
            b = goal - direction * (radius + 0.008)
            clearance = np.inf
            for j in range(len(task.names)):
                if j == i:
                    continue
                # Distance from object j to the segment the pushed object sweeps.
                t = np.clip(np.dot(positions[j] - a, b - a) / max(np.dot(b - a, b - a), 1e-9), 0, 1)
                clearance = min(clearance, float(np.linalg.norm(positions[j] - (a + t * (b - a)))))
            if clearance > best_clearance:
                best, best_clearance, self._object = (a, b), clearance, i
        return best

    def _plan_macro(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self._plan([
            (np.array([*a, self.SAFE_Z]), 1.2),
            (np.array([*a, self.PUSH_Z]), 0.7),
            (np.array([*b, self.PUSH_Z]), float(np.linalg.norm(b - a)) / self.SPEED),
            (np.array([*b, self.SAFE_Z]), 0.7),
        ])  # fmt: skip

    def _plan(self, path: list[tuple[np.ndarray, float]]) -> np.ndarray:
        plan = cartesian_path(self.ik, self._last, self._tip, path, self.hz, R_DOWN)
        self._tip = path[-1][0]
        return plan

    def act(self, physics: PandaPhysics, step: int) -> ActionChunk:
        events: tuple[str, ...] = ()
        if len(self._queue) == 0:
            push = self._next_push(physics)
            if push is not None:
                self.macro_actions.append(push)
                self._queue = self._plan_macro(*push)
                (ax, ay), (bx, by) = push
                events = (f"push:{self._object}:-:{np.hypot(bx - ax, by - ay):.3f}:{ax:.4f},{ay:.4f}:{bx:.4f},{by:.4f}",)
            elif not self._parked:
                self._parked = True
                self._queue = self._plan([(PARK, 1.5)])
        if len(self._queue) == 0:
            chunk = np.repeat(self._last[None], CHUNK, axis=0)
        else:
            idx = np.minimum(np.arange(CHUNK), len(self._queue) - 1)
            chunk = self._queue[idx]
            self._last = self._queue[0]
            self._queue = self._queue[1:]
        return ActionChunk(action=np.concatenate([chunk[0], [0.0]]), chunk=chunk.copy(), events=events)
