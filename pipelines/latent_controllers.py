"""Controllers that push by macro actions (study B), for `record --policy`.

Every one runs the pushes of `pipelines.sim.push_macro` inside an ordinary recorded
episode: after reset the arm parks out of the top camera's view; whenever a push has ended,
the controller looks at the top camera's segmentation (the foreground mask and the object
centroids), chooses the next macro action and executes its joint path. It records, on the
step it decides:

- the event `push:<object>:<direction>:<length>:<ax>,<ay>:<bx>,<by>` (table metres), or
  `push:stop` when it stops (`parse_push` reads it back);
- with a VAE: the current mask's latent (`<vae>`), the goal's (`<vae>_goal`, on the first
  decision) and, for the planner, the predicted next latent (`<vae>_predicted`), each with
  its decoded mask as the reconstruction.

Policies: `random-push[@seed]` (uniform over the pushes), `plan:<transition.pt>[@seed]`
(CEM over the latent transition model; its checkpoint names its VAE), `plan-oracle[@seed]`
(the same CEM on true goal positions, privileged) and
`rl:<agent.pt>` (a stable-baselines3 PPO agent trained by `pipelines.training.rl`, read by
`pipelines.models.ppo_agent.load_agent`: its tensors and `<agent>.json`, which names its
architecture and its VAE; stable-baselines3 `.zip` agents are refused, they unpickle code).
"""

from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.encoders import PerceptionOutput
from pipelines.errors import UsageError
from pipelines.latent_env import LatentCodec, observation_vector
from pipelines.sim.push_macro import (
    CAMERA,
    LENGTHS,
    MacroPushes,
    default_pushes,
    describe,
    goal_segmentation,
    mask_objects,
    n_actions,
    push_points,
)
from pipelines.sim.task import CHUNK, ActionChunk
from recorder.records import FIRST_OBJECT_ID, Latent, ModelSource

if TYPE_CHECKING:
    from pipelines.sim.env import PandaTaskEnv

PUSH_EVENT = "push"


def push_event(action: int, n_objects: int, a: np.ndarray | None = None, b: np.ndarray | None = None) -> str:
    """The event string of a decision (see the module docstring)."""
    choice = describe(action, n_objects)
    if choice is None or a is None or b is None:
        return f"{PUSH_EVENT}:stop"
    k, d, j = choice
    return f"{PUSH_EVENT}:{k}:{d}:{LENGTHS[j]:.3f}:{a[0]:.4f},{a[1]:.4f}:{b[0]:.4f},{b[1]:.4f}"


def parse_push(event: str) -> dict[str, Any] | None:
    """A push event's fields ({"stop": True} for a stop; direction None for the expert's
    pushes, which are not of the discrete set); None for other events."""
    parts = event.split(":")
    if parts[0] != PUSH_EVENT:
        return None
    if parts[1:] == ["stop"]:
        return {"stop": True}
    k, d, length, a, b = parts[1:]
    return {"stop": False, "object": int(k), "direction": None if d == "-" else int(d), "length": float(length),
            "a": [float(v) for v in a.split(",")], "b": [float(v) for v in b.split(",")]}


def _seeded(spec: str) -> tuple[str, int]:
    head, sep, seed = spec.rpartition("@")
    if sep and seed.isdigit():
        return head, int(seed)
    return spec, 0


class MacroController:
    """The shared loop; subclasses choose the action (`choose`)."""

    name = "macro"
    encoder: str | None = None

    def __init__(self, codec: LatentCodec | None = None, seed: int = 0) -> None:
        self.codec = codec
        self.seed = seed
        if codec is not None:
            self.encoder = codec.name

    def reset(self, env: PandaTaskEnv) -> None:
        self.n = int(env.config.n_objects)
        self.max_pushes = default_pushes(self.n)
        self.pushes = MacroPushes(env.model, env.config.control_hz, env.physics.joint_pos())
        self.queue = list(self.pushes.park())
        self.hold = env.physics.joint_pos()
        self.count, self.done = 0, False
        self.camera = next(c for c in env.camera_infos() if c.name == CAMERA)
        self.cam_index = env.config.cameras.index(CAMERA)
        self.goal_mask = (goal_segmentation(env) >= FIRST_OBJECT_ID).astype(np.uint8)
        self.centroids: np.ndarray | None = None
        self.rng = np.random.default_rng([self.seed, int(env.np_random_seed or 0)])
        self.z_goal = None if self.codec is None else self.codec.encode(self.goal_mask)[0]
        self._goal_sent = False

    def choose(self, mask: np.ndarray, z: np.ndarray | None, radii: np.ndarray) -> tuple[int, list[Latent]]:
        """The action for this state, and latents to record beside it."""
        raise NotImplementedError

    def _decide(self, env: PandaTaskEnv) -> tuple[tuple[str, ...], PerceptionOutput | None]:
        seg = env.frames(passes=("segmentation",))[self.cam_index].segmentation
        assert seg is not None, "the top camera records no segmentation"
        self.centroids, radii, _ = mask_objects(seg, self.camera, self.n, self.centroids)
        mask = (seg >= FIRST_OBJECT_ID).astype(np.uint8)
        latents: list[Latent] = []
        z = None
        if self.codec is not None:
            z, logvar = self.codec.encode(mask)
            latents.append(self.codec.record(self.codec.name, z, logvar))
            if not self._goal_sent:
                assert self.z_goal is not None
                latents.append(self.codec.record(f"{self.codec.name}_goal", self.z_goal))
                self._goal_sent = True
        action = 0
        if self.count < self.max_pushes:
            action, extra = self.choose(mask, z, radii)
            latents += extra
        a = b = None
        choice = describe(action, self.n)
        if choice is None:
            self.done = True
        else:
            k, d, j = choice
            a, b = push_points(self.centroids[k], float(radii[k]), d, LENGTHS[j])
            self.queue = list(self.pushes.push(a, b))
            self.count += 1
        out = PerceptionOutput(None, None, None, latents=tuple(latents)) if latents else None
        return (push_event(action, self.n, a, b),), out

    def act(self, env: PandaTaskEnv) -> tuple[ActionChunk, PerceptionOutput | None]:
        events, outputs = (), None
        if not self.queue and not self.done:
            events, outputs = self._decide(env)
        q = self.queue.pop(0) if self.queue else self.hold
        self.hold = q
        ahead = [q, *self.queue[: CHUNK - 1]]
        chunk = np.array(ahead + [ahead[-1]] * (CHUNK - len(ahead)))
        return ActionChunk(np.concatenate([q, [0.0]]), chunk, events), outputs


class RandomPushController(MacroController):
    """Uniformly random pushes (never stops early)."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__(None, seed)
        self.name = f"random-push@{seed}"

    def choose(self, mask: np.ndarray, z: np.ndarray | None, radii: np.ndarray) -> tuple[int, list[Latent]]:
        return int(self.rng.integers(1, n_actions(self.n))), []


class PlannerController(MacroController):
    """CEM over the latent transition model (`pipelines.latent_planner`)."""

    def __init__(self, path: pathlib.Path, seed: int = 0) -> None:
        from pipelines.models.registry import file_hash, load_checkpoint

        self.model, payload = load_checkpoint(path, expect="transition")
        vae = (payload.get("extra") or {}).get("vae")
        if not vae:
            raise UsageError(f"{path}: a transition checkpoint that names no VAE")
        super().__init__(LatentCodec(pathlib.Path(path).parent / vae), seed)
        self.name = f"plan:{pathlib.Path(path).stem}@{seed}"
        self.source = ModelSource("transition", file_hash(path), self.codec.resolution,  # type: ignore[union-attr]
                                  self.codec.resolution, "object_mask")  # type: ignore[union-attr]
        self.last_plan = None

    def choose(self, mask: np.ndarray, z: np.ndarray | None, radii: np.ndarray) -> tuple[int, list[Latent]]:
        from pipelines.latent_planner import plan

        assert z is not None and self.z_goal is not None and self.centroids is not None and self.codec is not None
        result = plan(self.model, z, self.z_goal, self.centroids, radii, self.rng)
        self.last_plan = result
        return result.action, [self.codec.record(f"{self.codec.name}_predicted", result.predicted,
                                                 source=self.source)]


class OraclePlannerController(MacroController):
    """The same CEM over the same pushes, on the true goal positions and the guessed object
    centres (privileged, like the expert): what the action set and the planner reach when
    the representation is not in the way."""

    def __init__(self, seed: int = 0) -> None:
        super().__init__(None, seed)
        self.name = f"plan-oracle@{seed}"

    def reset(self, env: PandaTaskEnv) -> None:
        super().reset(env)
        self.goals = np.asarray(env.task.goals, float).copy()  # type: ignore[attr-defined]

    def choose(self, mask: np.ndarray, z: np.ndarray | None, radii: np.ndarray) -> tuple[int, list[Latent]]:
        from pipelines.latent_planner import plan

        assert self.centroids is not None
        return plan(None, np.zeros(0), self.goals, self.centroids, radii, self.rng).action, []


class RLController(MacroController):
    """A PPO agent on [z, z_goal, centroids] (deterministic actions), loaded without unpickling.

    Raises:
        AgentFileError: A file `load_agent` refuses, or an agent that does not fit its VAE.
    """

    def __init__(self, path: pathlib.Path) -> None:
        from pipelines.models.ppo_agent import AgentFileError, load_agent

        self.agent = load_agent(path)
        meta, spec = self.agent.meta, self.agent.spec
        codec = LatentCodec(self.agent.weights.parent / meta.vae)
        if codec.sha256 != meta.vae_sha256:
            raise AgentFileError(f"{path}: refused: its VAE {codec.path} is not the one it was trained on (sha256)")
        size = 2 * codec.latent_dim + 2 * meta.n_objects
        actions = n_actions(meta.n_objects) - (0 if meta.stop else 1)
        if (spec.obs_dim, spec.n_actions) != (size, actions):
            raise AgentFileError(f"{path}: refused: a policy of {spec.obs_dim} inputs and {spec.n_actions} actions, "
                                 f"but {meta.n_objects} object(s) and its VAE need {size} and {actions}")
        super().__init__(codec, meta.seed)
        self.offset = 0 if meta.stop else 1  # an agent without the stop action
        self.name = f"rl:{self.agent.weights.stem}"

    def reset(self, env: PandaTaskEnv) -> None:
        if int(env.config.n_objects) != self.agent.meta.n_objects:
            raise UsageError(f"rl:{self.agent.weights}: an agent for {self.agent.meta.n_objects} object(s), "
                             f"the task has {env.config.n_objects} (--objects)")
        super().reset(env)

    def choose(self, mask: np.ndarray, z: np.ndarray | None, radii: np.ndarray) -> tuple[int, list[Latent]]:
        assert z is not None and self.z_goal is not None and self.centroids is not None
        return self.agent.act(observation_vector(z, self.z_goal, self.centroids)) + self.offset, []


def make_macro_controller(policy: str) -> MacroController | None:
    """The macro controller `policy` names, or None if it names none."""
    kind, sep, rest = policy.partition(":")
    for name, cls in (("random-push", RandomPushController), ("plan-oracle", OraclePlannerController)):
        if policy.startswith(name):
            head, seed = _seeded(policy)
            return cls(seed) if head == name else None
    if kind == "plan" and sep and rest:
        path, seed = _seeded(rest)
        return PlannerController(pathlib.Path(path), seed)
    if kind == "rl" and sep and rest:
        return RLController(pathlib.Path(rest))
    return None
