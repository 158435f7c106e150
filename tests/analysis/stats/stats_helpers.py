"""Synthetic clustered data for the statistics tests."""

from __future__ import annotations

import numpy as np

from analysis.stats import Design, Observations

DESIGN = Design(levels=("agent_seed", "episode", "item"), unit="item")
PAIRED = Design(levels=("agent_seed", "episode", "item"), unit="item", paired_on="scene_seed")


def labels(g: int, episodes: int, items: int) -> dict[str, np.ndarray]:
    """(G * E * I,) labels: agent seed, episode (restarting per agent), item, scene seed."""
    c = np.repeat(np.arange(g), episodes * items)
    e = np.tile(np.repeat(np.arange(episodes), items), g)
    i = np.tile(np.arange(items), g * episodes)
    return {"agent_seed": c, "episode": e, "item": i, "scene_seed": 1000 + c * episodes + e}


def clustered(
    rng: np.random.Generator,
    g: int,
    *,
    episodes: int = 3,
    items: int = 4,
    agent_sd: float = 0.5,
    episode_sd: float = 0.5,
    noise_sd: float = 1.0,
    shift: float = 0.0,
    metric: str = "reward",
) -> Observations:
    """Normal values with an agent, an episode and an item component."""
    a = rng.normal(0, agent_sd, g)[:, None, None]
    e = rng.normal(0, episode_sd, (g, episodes))[:, :, None]
    y = shift + a + e + rng.normal(0, noise_sd, (g, episodes, items))  # (G, E, I)
    return Observations(y.reshape(-1), labels(g, episodes, items), metric)


def cluster_means(obs: Observations) -> np.ndarray:
    """(G,) mean value of each agent seed."""
    c = obs.labels["agent_seed"]
    return np.bincount(c, obs.values) / np.bincount(c)
