"""Training the latent transition model on recorded macro-push transitions.

A transition is (pre-image, push, post-image) from a recorded episode of a macro
controller (`pipelines.latent_controllers`): the top-camera frame of a decision step, the
push its `push:` event names, and the frame of the next decision (the arm parked out of
view in both). Both frames go through the frozen VAE (`LatentCodec`); the model learns
z_post from (z_pre, push) with MSE on the latent means.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Sequence

import numpy as np
import torch

from analysis.replay import open_episode
from pipelines.latent_env import LatentCodec
from pipelines.models.registry import file_hash, save_checkpoint
from pipelines.models.transition import LatentTransition, TransitionConfig
from pipelines.sim.push_macro import CAMERA
from recorder.records import FIRST_OBJECT_ID


@dataclasses.dataclass
class Transitions:
    """Latent transitions: z (N, Z) before, push (N, 4) (ax, ay, bx, by), z_next (N, Z) after,
    episode (N,) the index of the episode file each came from."""

    z: np.ndarray
    push: np.ndarray
    z_next: np.ndarray
    episode: np.ndarray

    def subset(self, mask: np.ndarray) -> Transitions:
        return Transitions(self.z[mask], self.push[mask], self.z_next[mask], self.episode[mask])


def read_transitions(paths: Sequence[pathlib.Path], codec: LatentCodec) -> Transitions:
    """Every push of the episodes whose next frame is a decision's (parked arm), encoded."""
    from pipelines.latent_controllers import parse_push

    z, push, z_next, episode = [], [], [], []
    for e, path in enumerate(paths):
        with open_episode(path) as ep:
            steps = list(ep.steps())
            decisions = [(i, parse_push(ev)) for i, s in enumerate(steps) for ev in s.events if parse_push(ev)]
            for (i, p), (j, _) in zip(decisions, decisions[1:], strict=False):
                if p is None or p["stop"]:
                    continue
                masks = [(ep.frame(CAMERA, step=k).segmentation >= FIRST_OBJECT_ID).astype(np.uint8) for k in (i, j)]
                z.append(codec.encode(masks[0])[0])
                z_next.append(codec.encode(masks[1])[0])
                push.append([*p["a"], *p["b"]])
                episode.append(e)
    d = codec.latent_dim
    return Transitions(np.array(z, np.float32).reshape(-1, d), np.array(push, np.float32).reshape(-1, 4),
                       np.array(z_next, np.float32).reshape(-1, d), np.array(episode, int))


def errors(model: torch.nn.Module, data: Transitions) -> dict[str, float]:
    """Mean squared prediction error of the model and of "nothing moves" (z_next = z), and
    their ratio (below 1: the model predicts the change better than no change)."""
    with torch.no_grad():
        pred = model(torch.from_numpy(data.z), torch.from_numpy(data.push)).numpy()
    mse = float(((pred - data.z_next) ** 2).sum(1).mean()) if len(data.z) else float("nan")
    still = float(((data.z - data.z_next) ** 2).sum(1).mean()) if len(data.z) else float("nan")
    return {"mse": mse, "no_change_mse": still, "ratio": mse / still if still > 0 else float("nan"),
            "transitions": float(len(data.z))}


def train_transition(train: Transitions, val: Transitions, *, codec: LatentCodec, out: pathlib.Path,
                     epochs: int = 300, lr: float = 1e-3, batch_size: int = 64, seed: int = 0,
                     hidden: int = 256) -> dict[str, dict[str, float]]:
    """Trains the model (Adam, full epochs, the best validation epoch kept) and saves it
    beside its VAE's name; returns train and validation errors."""
    torch.manual_seed(seed)
    model = LatentTransition(TransitionConfig(latent_dim=codec.latent_dim, hidden=hidden))
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=1e-5)
    z, p, zn = (torch.from_numpy(a) for a in (train.z, train.push, train.z_next))
    gen = torch.Generator().manual_seed(seed)
    best, best_state, history = float("inf"), None, []
    for epoch in range(epochs):
        model.train()
        for idx in torch.randperm(len(z), generator=gen).split(batch_size):
            loss = ((model(z[idx], p[idx]) - zn[idx]) ** 2).sum(1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        model.eval()
        val_err = errors(model, val)["mse"] if len(val.z) else errors(model, train)["mse"]
        history.append({"epoch": epoch + 1, "val/mse": val_err})
        if val_err < best:
            best, best_state = val_err, {k: v.clone() for k, v in model.state_dict().items()}
    assert best_state is not None
    model.load_state_dict(best_state)
    model.eval()
    data_hash = file_hash(codec.path)
    save_checkpoint(out, model, data_hash=data_hash, epoch=epochs, history=history,
                    extra={"vae": os.path.relpath(codec.path, out.parent), "vae_sha256": codec.sha256,
                           "train_transitions": len(train.z), "val_transitions": len(val.z)})
    return {"train": errors(model, train), "val": errors(model, val)}
