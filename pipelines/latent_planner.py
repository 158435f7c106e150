"""Planning pushes in study B's latent space: the cross-entropy method over push sequences.

A candidate is a sequence of `horizon` discrete macro actions (`pipelines.sim.push_macro`:
stop, or object x direction x length). Its pushes are turned into table points from the
mask centroids, each moved by the pushes before it in the sequence (the planner's guess of
where an object goes), and rolled through the latent transition model; its cost is the
predicted final latent distance to the goal, plus `push_cost` per push. CEM keeps a
categorical distribution per horizon step, samples `samples` sequences, refits to the
`elites` best `iterations` times (smoothed), and returns the first action of the best
sequence seen (model-predictive control: the controller replans after every push).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from pipelines.sim.push_macro import DIRECTIONS, LENGTHS, n_actions, push_points


@dataclasses.dataclass(frozen=True)
class CEMConfig:
    """Attributes:
        horizon: Pushes per candidate sequence.
        samples: Sequences per iteration.
        iterations: Refits of the distribution.
        elites: Best sequences a refit uses.
        smoothing: Weight of the elites' frequencies in a refit (the rest: the old distribution).
        push_cost: Added to a sequence's cost per push (prefers fewer pushes on near ties).
        bounds: ((x0, x1), (y0, y1)) table area, metres: a sequence that would push an
            object's guessed centre outside is discarded (a table edge the latent cannot tell:
            an object pushed off the table leaves an empty mask, whose latent can be nearer
            the goal's than the object's own).
    """

    horizon: int = 2
    samples: int = 256
    iterations: int = 3
    elites: int = 24
    smoothing: float = 0.7
    push_cost: float = 0.01
    bounds: tuple[tuple[float, float], tuple[float, float]] = ((0.30, 0.72), (-0.28, 0.28))


@dataclasses.dataclass(frozen=True)
class Plan:
    """The planner's choice: its first action, that push's predicted next latent, the
    predicted cost of the whole sequence and the latent distance now."""

    action: int
    predicted: np.ndarray
    cost: float
    distance: float


def _pushes(actions: np.ndarray, centroids: np.ndarray, radii: np.ndarray,
            n_objects: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S,) actions -> (S, 4) push points, (S,) push mask, and the objects' moved centroids
    (S, n, 2) (each pushed object shifted by its displacement)."""
    s = len(actions)
    pts, pushing = np.zeros((s, 4)), actions > 0
    moved = centroids.copy()
    per_object = DIRECTIONS * len(LENGTHS)
    k, rest = np.divmod(np.maximum(actions - 1, 0), per_object)
    d, j = np.divmod(rest, len(LENGTHS))
    for i in np.flatnonzero(pushing):
        c = centroids[i, k[i]]
        a, b = push_points(c, float(radii[k[i]]), int(d[i]), LENGTHS[j[i]])
        pts[i] = (*a, *b)
        angle = 2.0 * np.pi * d[i] / DIRECTIONS
        moved[i, k[i]] = c + LENGTHS[j[i]] * np.array([np.cos(angle), np.sin(angle)])
    assert n_objects == centroids.shape[1]
    return pts, pushing, moved


@torch.no_grad()
def plan(model: torch.nn.Module | None, z: np.ndarray, z_goal: np.ndarray, centroids: np.ndarray,
         radii: np.ndarray, rng: np.random.Generator, cfg: CEMConfig = CEMConfig()) -> Plan:
    """The CEM plan from latent `z` towards `z_goal` (see the module docstring).

    With `model` None it plans on positions instead, the privileged control row: `z_goal`
    is then the (n, 2) true goal positions, the cost the mean distance of the guessed
    object centres to them, and `z` is unused (the plan's `predicted` holds the guessed
    centres after the first push)."""
    n = len(centroids)
    size = n_actions(n)
    probs = np.full((cfg.horizon, size), 1.0 / size)
    goal = torch.as_tensor(z_goal, dtype=torch.float32)
    best: tuple[float, int, np.ndarray] | None = None
    for _ in range(cfg.iterations):
        cdf = np.cumsum(probs, axis=1)
        u = rng.random((cfg.samples, cfg.horizon))
        seqs = np.stack([np.minimum((u[:, h, None] > cdf[h]).sum(1), size - 1) for h in range(cfg.horizon)], 1)
        zs = None if model is None else torch.as_tensor(np.repeat(z[None], cfg.samples, 0), dtype=torch.float32)
        cents = np.repeat(centroids[None], cfg.samples, 0)
        alive = np.ones(cfg.samples, bool)
        first = None
        pushes = np.zeros(cfg.samples)
        for h in range(cfg.horizon):
            acts = np.where(alive, seqs[:, h], 0)
            pts, pushing, cents = _pushes(acts, cents, radii, n)
            if zs is not None and model is not None:
                nxt = model(zs, torch.as_tensor(pts, dtype=torch.float32))
                zs = torch.where(torch.as_tensor(pushing)[:, None], nxt, zs)
            if h == 0:
                first = cents.reshape(cfg.samples, -1).copy() if zs is None else zs.numpy().copy()
            pushes += pushing
            alive &= pushing
            seqs[:, h] = acts
        (x0, x1), (y0, y1) = cfg.bounds
        outside = ((cents[..., 0] < x0) | (cents[..., 0] > x1) | (cents[..., 1] < y0) | (cents[..., 1] > y1)).any(1)
        if zs is None:
            reach = np.linalg.norm(cents - z_goal[None], axis=-1).mean(1)
        else:
            reach = torch.linalg.vector_norm(zs - goal, dim=1).numpy()
        cost = reach + cfg.push_cost * pushes + np.where(outside, np.inf, 0.0)
        order = np.argsort(cost)
        assert first is not None
        if best is None or cost[order[0]] < best[0]:
            best = (float(cost[order[0]]), int(seqs[order[0], 0]), first[order[0]])
        elite = seqs[order[: cfg.elites]]
        freq = np.stack([np.bincount(elite[:, h], minlength=size) / len(elite) for h in range(cfg.horizon)])
        probs = cfg.smoothing * freq + (1.0 - cfg.smoothing) * probs
    assert best is not None
    if model is None:
        distance = float(np.linalg.norm(centroids - z_goal, axis=-1).mean())
        now = centroids.reshape(-1)
    else:
        distance, now = float(np.linalg.norm(z - z_goal)), z
    if best[0] >= distance:  # no sequence is predicted to get closer: stop
        return Plan(0, np.asarray(now, np.float32), distance, distance)
    return Plan(best[1], best[2].astype(np.float32), best[0], distance)
