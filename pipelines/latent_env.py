"""Study B's masks as VAE latents: the codec every latent controller reads masks with, and the
gymnasium wrapper of `rolldeck/PushMacro-v0` an RL agent trains on.

`LatentCodec` encodes a top-camera foreground mask with study B's MLP VAE (the posterior
mean is the latent) and decodes latents back to masks. `LatentPushEnv` turns
`PushMacroEnv`'s observation into one vector, [z, z_goal, object centroids], and its reward
into the decrease of the latent distance ||z - z_goal|| ("latent") or of the true mean
object-to-goal distance, in decimetres ("oracle"): the oracle run separates what the
representation gets wrong from what RL gets wrong.
"""

from __future__ import annotations

import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pipelines.errors import UsageError
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.sim.push_macro import CAMERA, PushMacroEnv
from recorder.records import Latent, ModelSource

REWARDS = ("latent", "oracle")


class LatentCodec:
    """Study B's MLP VAE of one object count, frozen.

    Args:
        path: Its checkpoint (`mlp_vae`); the latent's name is the file's stem.
    """

    def __init__(self, path: pathlib.Path) -> None:
        self.net, _ = load_checkpoint(path, expect="mlp_vae")
        self.path = pathlib.Path(path)
        self.name = self.path.stem
        self.sha256 = file_hash(path)
        self.resolution = int(self.net.config.resolution)  # type: ignore[union-attr]
        self.latent_dim = int(self.net.config.latent_dim)  # type: ignore[union-attr]
        self.source = ModelSource("mlp_vae", self.sha256, self.resolution, self.resolution, "object_mask")

    def _check(self, mask: np.ndarray) -> None:
        if mask.shape != (self.resolution, self.resolution):
            raise UsageError(f"{self.path}: a {self.resolution} px VAE, but the camera gives {mask.shape[0]} px masks")

    @torch.no_grad()
    def encode(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, logvar) float32 of a (R, R) 0/1 mask."""
        self._check(mask)
        x = torch.from_numpy(np.asarray(mask, np.float32))[None, None]
        h = self.net.encoder(x)  # type: ignore[operator]
        mean, logvar = self.net.to_mean(h), self.net.to_logvar(h)  # type: ignore[operator]
        return mean[0].numpy().astype(np.float32), logvar[0].numpy().astype(np.float32)

    @torch.no_grad()
    def decode(self, z: np.ndarray) -> np.ndarray:
        """(R, R) uint8 round(255 p) of the decoded mask of latent `z`."""
        logits = self.net.decoder(torch.as_tensor(np.asarray(z, np.float32))[None])  # type: ignore[operator]
        p = torch.sigmoid(logits).reshape(self.resolution, self.resolution).numpy()
        return np.round(p * 255.0).astype(np.uint8)

    def record(self, name: str, mean: np.ndarray, logvar: np.ndarray | None = None,
               source: ModelSource | None = None) -> Latent:
        """A Latent record named `name` with its decoded mask as the reconstruction."""
        return Latent(name, np.asarray(mean, np.float32),
                      np.zeros_like(mean, np.float32) if logvar is None else np.asarray(logvar, np.float32),
                      self.decode(mean), camera=CAMERA, source=source or self.source)


def observation_vector(z: np.ndarray, z_goal: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """What the RL agent sees: [z, z_goal, centroids (x, y) flattened], float32."""
    return np.concatenate([z, z_goal, np.asarray(centroids, np.float32).ravel()]).astype(np.float32)


class LatentPushEnv(gym.Wrapper):
    """`PushMacroEnv` with a latent observation and a latent or oracle reward.

    Args:
        env: The macro environment.
        codec: The VAE of its object count.
        reward: "latent" or "oracle" (see the module docstring).
        stop: Keep the stop action; without it action a is the macro action a + 1 and every
            episode makes all its pushes (an agent that may stop learned to stop at once here:
            early random pushes make things worse more often than better).
    """

    def __init__(self, env: PushMacroEnv, codec: LatentCodec, reward: str = "latent", stop: bool = True) -> None:
        super().__init__(env)
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        self.codec, self.reward_kind, self.stop = codec, reward, stop
        if not stop:
            self.action_space = gym.spaces.Discrete(int(env.action_space.n) - 1)
        size = 2 * codec.latent_dim + 2 * env.n_objects
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self._z_goal = np.zeros(codec.latent_dim, np.float32)
        self._latent_distance = 0.0

    def _vector(self, obs: dict[str, Any]) -> np.ndarray:
        z = self.codec.encode(obs["mask"])[0]
        self._latent_distance = float(np.linalg.norm(z - self._z_goal))
        return observation_vector(z, self._z_goal, obs["objects"])

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._z_goal = self.codec.encode(obs["goal"])[0]
        vec = self._vector(obs)
        return vec, {**info, "latent_distance": self._latent_distance}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, oracle, terminated, truncated, info = self.env.step(int(action) + (0 if self.stop else 1))
        before = self._latent_distance
        vec = self._vector(obs)
        reward = before - self._latent_distance if self.reward_kind == "latent" else 10.0 * oracle
        return vec, float(reward), terminated, truncated, {**info, "latent_distance": self._latent_distance}
