"""PPO agents saved and loaded without unpickling anything: tensors plus a JSON config.

An agent is two files side by side, both written by `save_agent`:

- `<name>.pt`: the policy's `state_dict`, a tensors-only torch file, read through
  `pipelines.models.torch_files.load_tensors` (`weights_only`) like every checkpoint;
- `<name>.json`: {"format": "rolldeck-ppo-agent", "version": 1, "policy": {"observation":
  {"shape": [D], "dtype": "float32", "low": null | [D floats], "high": ...}, "actions":
  {"type": "discrete", "n": A}, "net_arch": {"pi": [...], "vf": [...]}, "activation":
  "tanh" | "relu"}, "vae", "vae_sha256", "reward", "seed", "stop", "n_objects", "config"}.

`load_agent` validates the JSON strictly, rebuilds stable-baselines3's `ActorCriticPolicy`
from it and loads the tensors only if every name and shape fits. stable-baselines3's own
`.zip` agents (`PPO.save`/`PPO.load`) `cloudpickle` parts of the file, so running one runs
whatever code it carries: they are refused unread, like any file rolldeck did not write.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import re
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from pipelines.models.torch_files import CheckpointError, load_tensors, replace_file, save_tensors

if TYPE_CHECKING:
    from stable_baselines3.common.policies import ActorCriticPolicy

AGENT_FORMAT = "rolldeck-ppo-agent"
AGENT_VERSION = 1
WEIGHTS_SUFFIX = ".pt"
CONFIG_SUFFIX = ".json"
ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
REWARDS = ("latent", "oracle")
MAX_WIDTH, MAX_LAYERS, MAX_DIM = 1024, 4, 4096
"""Bounds on what a config may ask to build (ours: two layers of 128, tens of inputs)."""
MAX_CONFIG_BYTES = 1 << 20
ONLY = f"rolldeck loads only <name>{WEIGHTS_SUFFIX} + <name>{CONFIG_SUFFIX} agents it wrote"


class AgentFileError(CheckpointError):
    """An agent file that rolldeck refuses: foreign, legacy, tampered or of another shape."""


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """What `ActorCriticPolicy` is rebuilt from (observation: a float32 vector).

    Attributes:
        obs_dim: Observation vector length.
        obs_low: Lower bounds (obs_dim finite floats), or None for unbounded.
        obs_high: Upper bounds, or None for unbounded.
        n_actions: Discrete actions.
        pi: Hidden layer widths of the policy net.
        vf: Hidden layer widths of the value net.
        activation: Hidden layer activation (a key of `ACTIVATIONS`).
    """

    obs_dim: int
    obs_low: tuple[float, ...] | None
    obs_high: tuple[float, ...] | None
    n_actions: int
    pi: tuple[int, ...]
    vf: tuple[int, ...]
    activation: str

    @classmethod
    def of_policy(cls, policy: ActorCriticPolicy) -> PolicySpec:
        """The spec of a trained policy (the kinds `build` makes only).

        Raises:
            ValueError: A policy this format cannot describe.
        """
        import gymnasium as gym
        from stable_baselines3.common.torch_layers import FlattenExtractor

        obs, act = policy.observation_space, policy.action_space
        if not (isinstance(obs, gym.spaces.Box) and len(obs.shape) == 1 and obs.dtype == np.float32):
            raise ValueError(f"only float32 vector observations are saved, not {obs}")
        if not (isinstance(act, gym.spaces.Discrete) and int(act.start) == 0):
            raise ValueError(f"only discrete actions from 0 are saved, not {act}")
        if policy.features_extractor_class is not FlattenExtractor or not policy.share_features_extractor:
            raise ValueError("only the MlpPolicy's shared flatten extractor is saved")
        names = {v: k for k, v in ACTIVATIONS.items()}
        if policy.activation_fn not in names:
            raise ValueError(f"activation {policy.activation_fn.__name__} is not one of {', '.join(ACTIVATIONS)}")
        arch = policy.net_arch
        pi, vf = (arch["pi"], arch["vf"]) if isinstance(arch, dict) else (arch, arch)
        bounded = bool(np.all(np.isfinite(obs.low)) and np.all(np.isfinite(obs.high)))
        if not bounded and (np.isfinite(obs.low).any() or np.isfinite(obs.high).any()):
            raise ValueError("observation bounds must be all finite or all infinite")
        return cls(int(obs.shape[0]), tuple(map(float, obs.low)) if bounded else None,
                   tuple(map(float, obs.high)) if bounded else None, int(act.n), tuple(map(int, pi)),
                   tuple(map(int, vf)), names[policy.activation_fn])

    def to_json(self) -> dict[str, Any]:
        """The config's "policy" object."""
        low = None if self.obs_low is None else list(self.obs_low)
        high = None if self.obs_high is None else list(self.obs_high)
        return {"observation": {"shape": [self.obs_dim], "dtype": "float32", "low": low, "high": high},
                "actions": {"type": "discrete", "n": self.n_actions},
                "net_arch": {"pi": list(self.pi), "vf": list(self.vf)}, "activation": self.activation}

    @classmethod
    def from_json(cls, doc: Any) -> PolicySpec:
        """Parses `to_json`'s object strictly.

        Raises:
            ValueError: What is wrong, naming the field.
        """
        doc = _fields(doc, "policy", {"observation", "actions", "net_arch", "activation"})
        obs = _fields(doc["observation"], "policy.observation", {"shape", "dtype", "low", "high"})
        shape = obs["shape"]
        if not (isinstance(shape, list) and len(shape) == 1 and _is_int(shape[0]) and 1 <= shape[0] <= MAX_DIM):
            raise ValueError(f"policy.observation.shape must be [D] with D in 1..{MAX_DIM}, got {_show(shape)}")
        dim = int(shape[0])
        if obs["dtype"] != "float32":
            raise ValueError(f"policy.observation.dtype must be 'float32', got {_show(obs['dtype'])}")
        low, high = (_bounds(obs[k], f"policy.observation.{k}", dim) for k in ("low", "high"))
        if (low is None) != (high is None):
            raise ValueError("policy.observation.low and .high must both be null or both be lists")
        if low is not None and high is not None and any(a > b for a, b in zip(low, high, strict=True)):
            raise ValueError("policy.observation.low must not exceed .high")
        acts = _fields(doc["actions"], "policy.actions", {"type", "n"})
        if acts["type"] != "discrete":
            raise ValueError(f"policy.actions.type must be 'discrete', got {_show(acts['type'])}")
        if not (_is_int(acts["n"]) and 1 <= acts["n"] <= MAX_DIM):
            raise ValueError(f"policy.actions.n must be an int in 1..{MAX_DIM}, got {_show(acts['n'])}")
        arch = _fields(doc["net_arch"], "policy.net_arch", {"pi", "vf"})
        pi, vf = (_widths(arch[k], f"policy.net_arch.{k}") for k in ("pi", "vf"))
        if doc["activation"] not in ACTIVATIONS:
            raise ValueError(f"policy.activation must be one of {', '.join(ACTIVATIONS)}, got {_show(doc['activation'])}")
        return cls(dim, low, high, int(acts["n"]), pi, vf, str(doc["activation"]))

    def build(self) -> ActorCriticPolicy:
        """A fresh `ActorCriticPolicy` of this shape (on the CPU, in eval mode)."""
        import gymnasium as gym
        from stable_baselines3.common.policies import ActorCriticPolicy

        inf = np.full(self.obs_dim, np.inf, np.float32)
        low = -inf if self.obs_low is None else np.asarray(self.obs_low, np.float32)
        high = inf if self.obs_high is None else np.asarray(self.obs_high, np.float32)
        policy = ActorCriticPolicy(gym.spaces.Box(low, high, (self.obs_dim,), np.float32),
                                   gym.spaces.Discrete(self.n_actions), _no_schedule,
                                   net_arch={"pi": list(self.pi), "vf": list(self.vf)},
                                   activation_fn=ACTIVATIONS[self.activation], ortho_init=False)
        policy.set_training_mode(False)
        return policy

    def n_parameters(self) -> int:
        """How many floats the state dict of `build()` holds."""

        def mlp(widths: tuple[int, ...]) -> tuple[int, int]:
            total, last = 0, self.obs_dim
            for w in widths:
                total, last = total + last * w + w, w
            return total, last

        (pi, pi_out), (vf, vf_out) = mlp(self.pi), mlp(self.vf)
        return pi + vf + pi_out * self.n_actions + self.n_actions + vf_out + 1


@dataclasses.dataclass(frozen=True)
class AgentMeta:
    """What rolldeck records about an agent beside its policy.

    Attributes:
        vae: Its VAE checkpoint, relative to the agent's folder.
        vae_sha256: That checkpoint's sha256 when the agent was trained.
        reward: "latent" or "oracle".
        seed: Training seed.
        stop: Whether action 0 is the stop action (without it action a is macro action a + 1).
        n_objects: The object count it pushes.
        config: The training settings (informational: names to numbers).
    """

    vae: str
    vae_sha256: str
    reward: str
    seed: int
    stop: bool
    n_objects: int
    config: dict[str, int | float]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> AgentMeta:
        """Parses the config's other fields strictly (ValueError naming the field)."""
        vae = doc["vae"]
        if not (isinstance(vae, str) and vae and len(vae) <= 4096 and "\0" not in vae
                and not os.path.isabs(vae)):  # fmt: skip
            raise ValueError(f"vae must be a relative path, got {_show(vae)}")
        if not (isinstance(doc["vae_sha256"], str) and re.fullmatch(r"[0-9a-f]{64}", doc["vae_sha256"])):
            raise ValueError(f"vae_sha256 must be 64 hex digits, got {_show(doc['vae_sha256'])}")
        if doc["reward"] not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {_show(doc['reward'])}")
        if not (_is_int(doc["seed"]) and doc["seed"] >= 0):
            raise ValueError(f"seed must be an int >= 0, got {_show(doc['seed'])}")
        if not isinstance(doc["stop"], bool):
            raise ValueError(f"stop must be true or false, got {_show(doc['stop'])}")
        if not (_is_int(doc["n_objects"]) and 1 <= doc["n_objects"] <= 3):
            raise ValueError(f"n_objects must be an int in 1..3, got {_show(doc['n_objects'])}")
        config = doc["config"]
        if not (isinstance(config, dict) and len(config) <= 64 and all(
                isinstance(k, str) and len(k) <= 64 and _is_number(v) for k, v in config.items())):
            raise ValueError("config must map at most 64 names to finite numbers")
        return cls(vae, doc["vae_sha256"], doc["reward"], int(doc["seed"]), doc["stop"], int(doc["n_objects"]),
                   dict(config))


@dataclasses.dataclass(frozen=True)
class Agent:
    """A loaded agent: its rebuilt policy (eval mode, CPU) and what its config says."""

    policy: ActorCriticPolicy
    spec: PolicySpec
    meta: AgentMeta
    weights: pathlib.Path

    def act(self, observation: np.ndarray) -> int:
        """The deterministic action of one (obs_dim,) float32 observation."""
        action, _ = self.policy.predict(np.asarray(observation, np.float32), deterministic=True)
        return int(action)


def agent_files(path: str | os.PathLike[str]) -> tuple[pathlib.Path, pathlib.Path]:
    """(weights, config) of the agent named `path` (its suffix replaced)."""
    path = pathlib.Path(path)
    return path.with_suffix(WEIGHTS_SUFFIX), path.with_suffix(CONFIG_SUFFIX)


def save_agent(path: str | os.PathLike[str], policy: ActorCriticPolicy, meta: AgentMeta) -> pathlib.Path:
    """Writes `<path>.pt` then `<path>.json` (each to a temp file renamed into place, so the
    config, written last, only exists beside complete weights); returns the weights' path.

    Raises:
        ValueError: A policy this format cannot describe.
    """
    spec = PolicySpec.of_policy(policy)
    weights, config = agent_files(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu", torch.float32).contiguous().clone() for k, v in policy.state_dict().items()}
    doc = {"format": AGENT_FORMAT, "version": AGENT_VERSION, "policy": spec.to_json(),
           **dataclasses.asdict(meta)}
    AgentMeta.from_json(doc)  # what load_agent would refuse is not written
    save_tensors(weights, state)
    replace_file(config, lambda f: f.write((json.dumps(doc, indent=2, allow_nan=False) + "\n").encode()))
    return weights


def load_agent(path: str | os.PathLike[str]) -> Agent:
    """The agent `path` names (`<name>.pt` or `<name>.json`), refusing anything else in one line.

    Raises:
        AgentFileError: A stable-baselines3 `.zip` or other foreign file, a missing file, a
            config that is not this format or is malformed, or weights that don't fit it.
    """
    path = pathlib.Path(path)
    if path.suffix == ".zip":
        raise AgentFileError(f"{path}: refused: stable-baselines3 zip agents unpickle code; {ONLY}")
    if path.suffix not in (WEIGHTS_SUFFIX, CONFIG_SUFFIX):
        raise AgentFileError(f"{path}: refused: not a rolldeck agent; {ONLY}")
    weights, config = agent_files(path)
    if not weights.is_file() or not config.is_file():
        raise AgentFileError(f"{path}: no agent (needs {weights.name} and {config.name} side by side)")
    doc = _read_config(config)
    try:
        spec = PolicySpec.from_json(doc["policy"])
        meta = AgentMeta.from_json(doc)
    except (ValueError, TypeError) as err:
        raise AgentFileError(f"{config}: refused: {err}") from err
    limit = 4 * spec.n_parameters() + (1 << 20)
    if weights.stat().st_size > limit:
        raise AgentFileError(f"{weights}: refused: {weights.stat().st_size} bytes, more than the weights of "
                             f"the policy {config.name} describes need")
    try:
        state = load_tensors(weights, what="tensors-only torch file")
    except CheckpointError as err:
        raise AgentFileError(f"{weights}: refused: {str(err).removeprefix(f'{weights}: ')}") from err
    policy = spec.build()
    _check_state(weights, config, state, policy.state_dict())
    policy.load_state_dict(state, strict=True)
    return Agent(policy, spec, meta, weights)


# -- helpers ----------------------------------------------------------------------------------


def _no_schedule(_: float) -> float:
    return 0.0  # a loaded policy is not trained further


def _read_config(config: pathlib.Path) -> dict[str, Any]:
    if config.stat().st_size > MAX_CONFIG_BYTES:
        raise AgentFileError(f"{config}: refused: over {MAX_CONFIG_BYTES} bytes, not an agent config")

    def no_constant(name: str) -> Any:
        raise ValueError(f"{name} is not a number")

    try:
        doc = json.loads(config.read_bytes().decode("utf-8"), parse_constant=no_constant)
    except (ValueError, UnicodeDecodeError) as err:
        raise AgentFileError(f"{config}: refused: not JSON ({str(err).splitlines()[0][:80]})") from err
    if not isinstance(doc, dict) or doc.get("format") != AGENT_FORMAT:
        raise AgentFileError(f"{config}: refused: not a rolldeck agent config (format {AGENT_FORMAT!r}); {ONLY} "
                             "(an agent of an older rolldeck must be retrained)")
    if not (_is_int(doc.get("version")) and doc["version"] == AGENT_VERSION):
        raise AgentFileError(f"{config}: refused: agent config version {_show(doc.get('version'))}, "
                             f"this rolldeck reads version {AGENT_VERSION}")
    fields = {"format", "version", "policy", *(f.name for f in dataclasses.fields(AgentMeta))}
    try:
        return _fields(doc, "the agent config", fields)
    except ValueError as err:
        raise AgentFileError(f"{config}: refused: {err}") from err


def _check_state(weights: pathlib.Path, config: pathlib.Path, state: Any, want: dict[str, torch.Tensor]) -> None:
    """Refuses a loaded file unless it is exactly `want`'s names, shapes, float32 and finite."""
    bad = f"{weights}: refused: weights don't fit the policy {config.name} describes"
    if not (isinstance(state, dict) and all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                            for k, v in state.items())):  # fmt: skip
        raise AgentFileError(f"{bad}: not a dict of named tensors")
    missing, unexpected = sorted(set(want) - set(state)), sorted(set(state) - set(want))
    if missing or unexpected:
        raise AgentFileError(f"{bad}: missing {_show(missing)}, unexpected {_show(unexpected)}")
    for name, tensor in want.items():
        got = state[name]
        if tuple(got.shape) != tuple(tensor.shape):
            raise AgentFileError(f"{bad}: {name} is {tuple(got.shape)}, the config needs {tuple(tensor.shape)}")
        if got.dtype != torch.float32 or not bool(torch.isfinite(got).all()):
            raise AgentFileError(f"{bad}: {name} is not finite float32")


def _fields(doc: Any, where: str, keys: set[str]) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise ValueError(f"{where} must be an object, got {_show(doc)}")
    missing, unknown = sorted(keys - set(doc)), sorted(set(doc) - keys)
    if missing or unknown:
        raise ValueError(f"{where}: " + "; ".join(
            ([f"missing {', '.join(missing)}"] if missing else []) + ([f"unknown {_show(unknown)}"] if unknown else [])))
    return doc


def _bounds(value: Any, where: str, dim: int) -> tuple[float, ...] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == dim and all(_is_number(v) for v in value)):
        raise ValueError(f"{where} must be null or {dim} finite numbers")
    return tuple(float(v) for v in value)


def _widths(value: Any, where: str) -> tuple[int, ...]:
    if not (isinstance(value, list) and len(value) <= MAX_LAYERS
            and all(_is_int(w) and 1 <= w <= MAX_WIDTH for w in value)):  # fmt: skip
        raise ValueError(f"{where} must be at most {MAX_LAYERS} widths in 1..{MAX_WIDTH}, got {_show(value)}")
    return tuple(int(w) for w in value)


def _is_int(value: Any) -> bool:
    return type(value) is int


def _is_number(value: Any) -> bool:
    return (type(value) is int or type(value) is float) and math.isfinite(value)


def _show(value: Any) -> str:
    """A short, escaped rendering of a value from a file (for one-line messages)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
