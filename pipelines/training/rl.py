"""Training study B's RL agent: stable-baselines3 PPO on `rolldeck/PushMacro-v0` latents.

The agent sees [z, z_goal, object centroids] (`pipelines.latent_env.LatentPushEnv`) and is
rewarded by the decrease of the latent distance to the goal ("latent") or of the true
object-to-goal distance ("oracle"). The learning curve is recorded as a training run
(`<agent>.train.mcap`, one entry per PPO rollout: episode return, success, final true and
latent distances, pushes); the agent is `<agent>.pt` (the policy's tensors) and
`<agent>.json` (its architecture and its VAE), `pipelines.models.ppo_agent`'s format: nothing
in it is unpickled when it is loaded, unlike stable-baselines3's own `.zip`. PPO rather than
DQN: it needs no replay buffer tuning. The agent has no stop action: it makes every push of
the episode (`LatentPushEnv`'s `stop`).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Any

import numpy as np
import torch

from pipelines.latent_env import LatentCodec, LatentPushEnv
from pipelines.models.ppo_agent import AgentMeta, agent_files, save_agent
from pipelines.sim.push_macro import PushMacroEnv
from recorder.training_run import TrainingRunWriter


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """Attributes:
        timesteps: Macro steps (pushes) of training.
        n_steps: Pushes per PPO rollout (one training-run entry each).
        batch_size: PPO minibatch.
        epochs: PPO epochs per rollout.
        lr: Adam learning rate.
        gamma: Discount per push.
        hidden: Width of the two hidden layers of policy and value nets.
    """

    timesteps: int = 3000
    n_steps: int = 200
    batch_size: int = 50
    epochs: int = 10
    lr: float = 3e-4
    gamma: float = 0.95
    hidden: int = 128


def _callback(log: TrainingRunWriter) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        """Logs the episodes that ended during each rollout."""

        def __init__(self) -> None:
            super().__init__()
            self.rollout = 0
            self.episodes: list[dict[str, float]] = []
            self.current = 0.0

        def _on_step(self) -> bool:
            self.current += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                info = self.locals["infos"][0]
                self.episodes.append({"return": self.current, "success": float(info["success"]),
                                      "final_distance": float(info["mean_distance"]),
                                      "latent_distance": float(info["latent_distance"]),
                                      "pushes": float(info["pushes"])})
                self.current = 0.0
            return True

        def _on_rollout_end(self) -> None:
            self.rollout += 1
            row: dict[str, float] = {"timesteps": float(self.num_timesteps), "episodes": float(len(self.episodes))}
            for key in ("return", "success", "final_distance", "latent_distance", "pushes"):
                row[f"train/{key}"] = float(np.mean([e[key] for e in self.episodes])) if self.episodes else float("nan")
            log.log(self.rollout, row)
            self.episodes = []

    return Curve()


def train_ppo(env: Any, *, seed: int, cfg: RLConfig = RLConfig(), callback: Any = None) -> Any:
    """A stable-baselines3 PPO (MlpPolicy, two hidden layers of `cfg.hidden`) trained on `env`."""
    from stable_baselines3 import PPO

    torch.manual_seed(seed)
    agent = PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.epochs,
                learning_rate=cfg.lr, gamma=cfg.gamma, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": [cfg.hidden, cfg.hidden]})
    agent.learn(total_timesteps=cfg.timesteps, callback=callback, progress_bar=False)
    return agent


def train_agent(vae: pathlib.Path, n_objects: int, *, reward: str, seed: int, out: pathlib.Path,
                cfg: RLConfig = RLConfig(), quiet: bool = True) -> pathlib.Path:
    """Trains one PPO agent and writes `<out>.pt`, `<out>.json` (last) and `<out>.train.mcap`
    (`out`'s suffix replaced); returns the weights' path."""
    codec = LatentCodec(vae)
    env = LatentPushEnv(PushMacroEnv(n_objects, resolution=codec.resolution), codec, reward, stop=False)
    weights, _ = agent_files(out)
    weights.parent.mkdir(parents=True, exist_ok=True)
    meta = AgentMeta(vae=os.path.relpath(vae, weights.parent), vae_sha256=codec.sha256, reward=reward, seed=seed,
                     stop=False, n_objects=n_objects, config=dataclasses.asdict(cfg))
    try:
        curve = weights.with_suffix(".train.mcap")
        with TrainingRunWriter(curve, {"model": "ppo", **dataclasses.asdict(meta)}) as log:
            agent = train_ppo(env, seed=seed, cfg=cfg, callback=_callback(log))
            log.finish()
        return save_agent(weights, agent.policy, meta)
    finally:
        env.close()
