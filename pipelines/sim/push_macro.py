"""`rolldeck/PushMacro-v0`: study B's push task, one step = one macro push.

A macro push moves the fingertips (closed, pointing down) above a table point A, down,
slides them to B, lifts and parks the arm out of the top camera's view, so that every
observation shows the whole table. The push is chosen from a discrete set *relative to the
objects the top camera's mask shows*: object k (its mask centroid, projected onto the table),
one of `DIRECTIONS` directions, one of `LENGTHS` displacements; action 0 stops the
episode. Why discrete and object-relative: a continuous (A, B) mostly misses every object,
so neither a planner nor an RL agent would learn from its samples within a CPU budget,
while "which object, which way, how far" is what the expert decides too. The executed
(A, B) table points are what the latent transition model sees, so it does not depend on
this choice.

Observation: the top camera's foreground mask of the current state (uint8 0/1), the goal
arrangement's mask, and the objects' mask centroids (table x, y; the last seen where an
object is hidden). Only macro-step boundaries are rendered (one segmentation pass).
Reward: decrease of the true mean object-to-goal distance (the oracle; the latent wrapper
of `pipelines.latent_env` replaces it). Success: every object within `GOAL_TOLERANCE` of its
goal (per-object score >= 0.5).

`MacroPushes` holds what a recorded rollout and this environment share (the joint paths and
the action decoding), so a controller of `pipelines.latent_controllers` run by `record`
executes exactly the pushes this environment trains on.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from pipelines.sim.config import TaskConfig, default_config
from pipelines.sim.env import PandaTaskEnv
from pipelines.sim.ik import SiteIK
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.push import ARM_AWAY, DOWN_SEED, PARK, R_DOWN, PushTask
from pipelines.sim.task import min_jerk
from recorder.records import FIRST_OBJECT_ID, CameraInfo

CAMERA = "top"
DIRECTIONS = 16
"""Push directions, evenly spaced from +x (away from the robot)."""
LENGTHS = (0.03, 0.06, 0.12, 0.24)
"""Object displacements a push aims for, metres."""
GOAL_TOLERANCE = 0.05
"""An object is at its goal within this distance (m): its score exp(-ln4 d/0.1) >= 0.5."""
SAFE_Z, PUSH_Z = 0.17, 0.022
"""Transit and pushing heights of the fingertips, metres (as `PushExpert`)."""
PLANE_Z = 0.03
"""Height at which mask centroids are projected onto the table (about the objects' middle)."""
SPEED = 0.12
"""Sliding speed, m/s."""
PARK_SECONDS, SETTLE = 1.5, 1.0
"""Seconds of the joint-space move to the park pose, and of holding it before the camera
looks: the joints lag their targets by about a second on this move."""
CLEARANCE = 0.035
"""The fingertips start this far behind the object's edge."""


def default_pushes(n_objects: int) -> int:
    """Macro steps per episode: twice the pushes the expert needs, plus two."""
    return 2 * n_objects + 2


def macro_config(n_objects: int, *, resolution: int = 64, mesh: str = "collision",
                 max_pushes: int | None = None) -> TaskConfig:
    """The push config of macro episodes: the top camera only, and long enough for
    `max_pushes` pushes of the longest kind (a recorded rollout truncates where this env does)."""
    pushes = default_pushes(n_objects) if max_pushes is None else max_pushes
    return default_config("push", cameras=(CAMERA,), resolution=resolution, mesh=mesh, n_objects=n_objects,
                          depth=False, episode_seconds=2.0 + 7.0 * pushes)


def n_actions(n_objects: int) -> int:
    """Size of the discrete action set: stop, then object x direction x length."""
    return 1 + n_objects * DIRECTIONS * len(LENGTHS)


def describe(action: int, n_objects: int) -> tuple[int, int, int] | None:
    """(object, direction, length index) of an action; None for stop."""
    if not 0 <= action < n_actions(n_objects):
        raise ValueError(f"action must be in 0..{n_actions(n_objects) - 1}, got {action}")
    if action == 0:
        return None
    k, rest = divmod(action - 1, DIRECTIONS * len(LENGTHS))
    d, j = divmod(rest, len(LENGTHS))
    return k, d, j


def push_points(centre: np.ndarray, radius: float, direction: int, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip start A and end B (table x, y) that push an object at `centre` by `length`."""
    angle = 2.0 * np.pi * direction / DIRECTIONS
    u = np.array([np.cos(angle), np.sin(angle)])
    return centre - u * (radius + CLEARANCE), centre + u * (length - radius - 0.008)


def mask_objects(seg: np.ndarray, camera: CameraInfo, n_objects: int,
                 previous: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per object instance: centroid on the table (x, y), footprint radius (m) and visible
    pixel count, from a segmentation image (the last `previous` centroid where hidden)."""
    centroids = np.zeros((n_objects, 2)) if previous is None else previous.copy()
    radii, pixels = np.full(n_objects, 0.03), np.zeros(n_objects, int)
    w, x, y, z = camera.wxyz
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    origin = np.asarray(camera.position)
    metres_per_px = (origin[2] - PLANE_Z) / camera.fx
    for k in range(n_objects):
        vs, us = np.nonzero(seg == FIRST_OBJECT_ID + k)
        pixels[k] = len(us)
        if not len(us):
            continue
        ray = rot @ np.array([(us.mean() + 0.5 - camera.cx) / camera.fx, (vs.mean() + 0.5 - camera.cy) / camera.fy, 1.0])
        t = (PLANE_Z - origin[2]) / ray[2]
        centroids[k] = (origin + t * ray)[:2]
        radii[k] = float(np.sqrt(len(us) / np.pi) * metres_per_px)
    return centroids, radii, pixels


class MacroPushes:
    """The joint-target paths of macro pushes, from wherever the last path ended.

    Args:
        model: The push scene.
        control_hz: Control rate (targets per second).
        start: The arm joints the first path starts from.
    """

    def __init__(self, model: mujoco.MjModel, control_hz: float, start: np.ndarray) -> None:
        self.ik = SiteIK(model, "fingertip")
        self.hz = control_hz
        self.q = np.asarray(start, dtype=float).copy()
        self.tip, _ = self.ik.site_pose(self.q)
        self.low, self.high = PandaPhysics(model, mujoco.MjData(model)).joint_limits()
        self.park_q, _ = self.ik.solve(DOWN_SEED, PARK, R_DOWN, iterations=200)

    def _path(self, waypoints: list[tuple[np.ndarray, float]]) -> np.ndarray:
        out = []
        for waypoint, seconds in waypoints:
            tip = self.tip
            for w in min_jerk(max(int(round(seconds * self.hz)), 1)):
                q, _ = self.ik.solve(self.q, tip + w * (waypoint - tip), R_DOWN, iterations=30)
                self.q = np.clip(q, self.low, self.high)  # solve on from a reachable pose
                out.append(self.q)
            self.tip = waypoint
        return np.array(out)

    def park(self) -> np.ndarray:
        """To the park pose, out of the top camera's view, in joint space (one arm
        configuration every time: a Cartesian path there ended in configurations that sag
        back into view), then held for `SETTLE` seconds."""
        start = self.q
        moves = [start + w * (self.park_q - start) for w in min_jerk(max(int(round(PARK_SECONDS * self.hz)), 1))]
        hold = [self.park_q] * max(int(round(SETTLE * self.hz)), 1)
        self.q, self.tip = self.park_q.copy(), PARK.copy()
        return np.array(moves + hold)

    def push(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Above A, down, slide to B, up, back to the park pose."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        return np.concatenate([self._push(a, b), self.park()])

    def _push(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self._path([
            (np.array([*a, SAFE_Z]), 1.0),
            (np.array([*a, PUSH_Z]), 0.7),
            (np.array([*b, PUSH_Z]), max(float(np.linalg.norm(b - a)) / SPEED, 0.3)),
            (np.array([*b, PUSH_Z]), 0.3),
            (np.array([*b, SAFE_Z]), 0.5),
        ])  # fmt: skip


def goal_segmentation(env: PandaTaskEnv) -> np.ndarray:
    """The top camera's segmentation of the episode's goal arrangement (objects at their
    goals, yaw 0, arm swung away), rendered on a scratch copy: the episode is untouched."""
    data = mujoco.MjData(env.model)
    data.qpos[:] = env.data.qpos
    physics = PandaPhysics(env.model, data)
    task = env.task
    assert isinstance(task, PushTask)
    task.set_goal_state(physics)
    physics.set_joint_pos(ARM_AWAY)
    mujoco.mj_forward(env.model, data)
    return env.render_state(data, CAMERA, ("segmentation",))["segmentation"]


def true_distances(env: PandaTaskEnv) -> np.ndarray:
    """(n,) true object-to-goal distances on the table, metres."""
    task = env.task
    assert isinstance(task, PushTask)
    return np.linalg.norm(task.object_positions(env.physics)[:, :2] - task.goals, axis=1)


class PushMacroEnv(gym.Env):
    """Push with macro actions (see the module docstring).

    Args:
        n_objects: Objects on the table, 1 to 3.
        resolution: Top camera image side.
        mesh: Meshes the camera renders ("collision": the silhouettes are the same).
        max_pushes: Macro steps per episode (None: `default_pushes`).
    """

    metadata = {"render_modes": []}

    def __init__(self, n_objects: int = 1, resolution: int = 64, mesh: str = "collision",
                 max_pushes: int | None = None) -> None:
        self.n_objects = int(n_objects)
        self.max_pushes = default_pushes(self.n_objects) if max_pushes is None else int(max_pushes)
        self.env = PandaTaskEnv(macro_config(self.n_objects, resolution=resolution, mesh=mesh,
                                             max_pushes=self.max_pushes))
        res, n = resolution, self.n_objects
        self.observation_space = gym.spaces.Dict({
            "mask": gym.spaces.Box(0, 1, (res, res), np.uint8),
            "goal": gym.spaces.Box(0, 1, (res, res), np.uint8),
            "objects": gym.spaces.Box(-2.0, 2.0, (n, 2), np.float32),
        })  # fmt: skip
        self.action_space = gym.spaces.Discrete(n_actions(n))
        self._camera: CameraInfo | None = None
        self.pushes: MacroPushes | None = None
        self.centroids = np.zeros((n, 2))
        self.radii = np.full(n, 0.03)
        self.goal = np.zeros((res, res), np.uint8)
        self.count = 0
        self._distance = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        self.env.reset(seed=seed)
        self._camera = self.env.camera_infos()[0]
        self.pushes = MacroPushes(self.env.model, self.env.config.control_hz, self.env.physics.joint_pos())
        self._run(self.pushes.park())
        self.goal = (goal_segmentation(self.env) >= FIRST_OBJECT_ID).astype(np.uint8)
        self.count = 0
        self._distance = float(true_distances(self.env).mean())
        return self._observe(), self._info(None)

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        assert self.pushes is not None, "reset was not called"
        choice = describe(int(action), self.n_objects)
        if choice is None:
            return self._observe(render=False), 0.0, True, False, self._info(None)
        k, d, j = choice
        a, b = push_points(self.centroids[k], self.radii[k], d, LENGTHS[j])
        truncated = self._run(self.pushes.push(a, b))
        self.count += 1
        before, self._distance = self._distance, float(true_distances(self.env).mean())
        truncated = truncated or self.count >= self.max_pushes
        return self._observe(), before - self._distance, False, truncated, self._info((a, b))

    def close(self) -> None:
        self.env.close()

    def _run(self, path: np.ndarray) -> bool:
        """Steps the joint targets of `path`; True if the episode's time ran out on the way."""
        for q in path:
            truncated = self.env.step(np.concatenate([q, [0.0]]))[3]
            if truncated:
                return True
        return False

    def _observe(self, render: bool = True) -> dict[str, Any]:
        assert self._camera is not None
        if render:
            seg = self.env.frames(passes=("segmentation",))[0].segmentation
            assert seg is not None
            self.seg = seg
            self.centroids, self.radii, _ = mask_objects(seg, self._camera, self.n_objects, self.centroids)
        return {"mask": (self.seg >= FIRST_OBJECT_ID).astype(np.uint8), "goal": self.goal.copy(),
                "objects": self.centroids.astype(np.float32)}

    def _info(self, push: tuple[np.ndarray, np.ndarray] | None) -> dict[str, Any]:
        dist = true_distances(self.env)
        return {"distances": dist, "mean_distance": float(dist.mean()),
                "success": bool(np.all(dist <= GOAL_TOLERANCE)), "pushes": self.count, "push": push}
