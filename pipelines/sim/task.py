"""The task interface and registry: each task fills in fixed hooks (dm_control style)."""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar

import mujoco
import numpy as np

from pipelines.sim.config import TaskConfig
from pipelines.sim.errors import ConfigError
from pipelines.sim.ik import SiteIK
from pipelines.sim.panda import PandaPhysics
from pipelines.sim.scene import ObjectSpec, SceneXml, build_scene

CHUNK = 10
"""Length of an action chunk (future joint targets), as in study A's policy."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The task's verdict on the current state.

    Attributes:
        reward: Reward in [0, 100] (pour: % of spheres in the target; push: 100 x score).
        success: Whether the state counts as success.
        terms: Named reward components.
        events: What happened since the previous evaluation.
    """

    reward: float
    success: bool
    terms: dict[str, float]
    events: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class ActionChunk:
    """A policy output: the command for this step and the planned future.

    Attributes:
        action: (8,) 7 joint targets (rad) and the gripper opening (m).
        chunk: (CHUNK, 7) joint targets for this and the next CHUNK - 1 steps.
        events: What the policy decided at this step (recorded with the step's events),
            e.g. a macro push.
    """

    action: np.ndarray
    chunk: np.ndarray
    events: tuple[str, ...] = ()


class Task(abc.ABC):
    """A Panda task: its scene, episode initialisation, reward and scripted expert."""

    name: ClassVar[str]
    ik_site: ClassVar[str]
    """The site the task's expert places with inverse kinematics."""

    def __init__(self, config: TaskConfig) -> None:
        self.config = config
        self._ik: SiteIK | None = None

    def _solver(self, model: mujoco.MjModel) -> SiteIK:
        """The IK solver for `ik_site` on `model` (built once per model)."""
        if self._ik is None or self._ik.model is not model:
            self._ik = SiteIK(model, self.ik_site)
        return self._ik

    def _build_scene(self, world: list[str], hand: str, objects: list[ObjectSpec]) -> SceneXml:
        """Assembles the task's scene around the Panda with the config's render settings."""
        return build_scene(
            f"rolldeck_{self.name}",
            world_bodies="\n".join(world),
            hand_bodies=hand,
            objects=tuple(objects),
            offscreen_size=self.config.resolution,
            antialias=self.config.antialias,
        )

    @abc.abstractmethod
    def scene(self) -> SceneXml:
        """Builds the scene (called once per environment)."""

    @abc.abstractmethod
    def initialize_episode(self, physics: PandaPhysics, rng: np.random.Generator) -> None:
        """Randomises the episode's initial state in place."""

    @abc.abstractmethod
    def evaluate(self, physics: PandaPhysics) -> Evaluation:
        """Scores the current state; also tracks events since the previous call."""

    @abc.abstractmethod
    def make_expert(self, physics: PandaPhysics, rng: np.random.Generator) -> Expert:
        """Returns a scripted expert for the episode just initialised."""

    def facts(self) -> dict[str, Any]:
        """Episode facts for the record (target position, goals, ...), JSON-serialisable."""
        return {}

    def present_objects(self, scene: SceneXml) -> tuple[tuple[int, ObjectSpec], ...]:
        """(index in `scene.objects`, instance as it is this episode) of every object in
        the episode; the instance id is FIRST_OBJECT_ID + index. Default: all, as built.
        A task whose scene holds a pool of objects lists only those it placed."""
        return tuple(enumerate(scene.objects))

    def episode_scene(self, scene: SceneXml) -> SceneXml:
        """The scene as this episode looks (for viewers that rebuild it): same bodies, with
        the episode's colours and sizes. Default: `scene` itself."""
        return scene


class Expert(abc.ABC):
    """A scripted policy with privileged access to the simulation."""

    @abc.abstractmethod
    def act(self, physics: PandaPhysics, step: int) -> ActionChunk:
        """Returns the command to apply at control step `step` (0-based)."""


class PlannedExpert(Expert):
    """An expert that planned every joint target up front.

    Args:
        plan: (T, 7) joint targets, one per control step.
        gripper: Gripper opening command, metres.
    """

    def __init__(self, plan: np.ndarray, gripper: np.ndarray | float) -> None:
        self.plan = np.asarray(plan, dtype=float)
        self.gripper = np.broadcast_to(np.asarray(gripper, dtype=float), (len(self.plan),))

    def act(self, physics: PandaPhysics, step: int) -> ActionChunk:
        last = len(self.plan) - 1
        idx = np.minimum(np.arange(step, step + CHUNK), last)
        chunk = self.plan[idx]
        action = np.concatenate([chunk[0], [self.gripper[min(step, last)]]])
        return ActionChunk(action=action, chunk=chunk.copy())


_TASKS: dict[str, type[Task]] = {}


def register(cls: type[Task]) -> type[Task]:
    """Class decorator adding a task to the registry under `cls.name`."""
    _TASKS[cls.name] = cls
    return cls


def make_task(config: TaskConfig) -> Task:
    """Builds the task `config.task` names."""
    _load_builtin_tasks()
    try:
        cls = _TASKS[config.task]
    except KeyError:
        raise ConfigError(f"unknown task {config.task!r} (known: {', '.join(_TASKS)})") from None
    return cls(config)


def task_names() -> tuple[str, ...]:
    """Names of every registered task."""
    _load_builtin_tasks()
    return tuple(_TASKS)


def _load_builtin_tasks() -> None:
    import importlib

    for module in ("pour", "push", "pour_hard", "act"):
        try:
            importlib.import_module(f"pipelines.sim.{module}")
        except ModuleNotFoundError as err:
            if err.name != f"pipelines.sim.{module}":
                raise


def min_jerk(n: int) -> np.ndarray:
    """(n,) min-jerk interpolation weights from 0 (exclusive) to 1 (inclusive)."""
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5

