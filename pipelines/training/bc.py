"""Behaviour cloning from recorded demonstrations (study A).

`demo_pairs` reads the demonstration run through replay: for every step t of every
episode, the representation of the frame at t (from the recorded slot sets and latents
where the demos carry them, else by running the frozen encoder on the recorded frame; the
images are encoded once, up front), the joint angles at t, and the chunk of 10 joint
targets the expert planned at t (recorded with step t + 1, the step it produced).
`train_bc` fits one policy to them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from analysis.replay import open_episode, open_run
from pipelines.encoders import PerceptionOutput
from pipelines.models.bc import BCConfig, BCPolicy
from pipelines.representations import (
    Encoded,
    FamilyEncoder,
    RepresentationSpec,
    encoder_key,
    family_encoder,
    vector,
)
from pipelines.training.common import LoopConfig, train_loop
from recorder.schema import SLOTS_TOPIC, latent_topic


@dataclasses.dataclass
class DemoPairs:
    """Observation -> planned chunk pairs of a demonstration run.

    Attributes:
        features: Representation name -> (N, d) float32 vectors.
        joints: (N, 7) joint angles.
        targets: (N, chunk, 7) joint targets.
        episode: (N,) episode (0..E-1) of each pair; step: (N,) its step.
        gripper: The demos' (constant) gripper command.
        sources: The E episode files.
        encoder_hashes: Checkpoint hashes of the encoders behind the features.
    """

    features: dict[str, np.ndarray]
    joints: np.ndarray
    targets: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    gripper: float
    sources: list[str]
    encoder_hashes: dict[str, str]

    def save(self, path: pathlib.Path) -> None:
        arrays = {f"features/{k}": v for k, v in self.features.items()}
        np.savez(path, joints=self.joints, targets=self.targets, episode=self.episode, step=self.step,
                 gripper=np.float64(self.gripper), sources=np.array(self.sources),
                 hashes=np.array([f"{k}={v}" for k, v in self.encoder_hashes.items()]), **arrays)

    def with_features(self, other: DemoPairs) -> DemoPairs:
        """These pairs with `other`'s representations added (`other`: the same demos encoded
        by further representations).

        Raises:
            ValueError: `other` holds other demos.
        """
        names = [pathlib.Path(p).name for p in self.sources]  # the folder may have moved
        if [pathlib.Path(p).name for p in other.sources] != names or not np.array_equal(other.step, self.step) \
                or not np.array_equal(other.episode, self.episode):
            raise ValueError("the added features come from other demos")
        return dataclasses.replace(self, features={**self.features, **other.features},
                                   encoder_hashes={**self.encoder_hashes, **other.encoder_hashes})

    @classmethod
    def load(cls, path: pathlib.Path, features: Sequence[str] | None = None) -> DemoPairs:
        """Reads the pairs; only the named representations' features when `features` is given."""
        with np.load(path) as z:
            names = [k.split("/", 1)[1] for k in z.files if k.startswith("features/")]
            features_ = {n: z[f"features/{n}"] for n in names if features is None or n in features}
            hashes = dict(str(h).split("=", 1) for h in z["hashes"])
            return cls(features_, z["joints"], z["targets"], z["episode"], z["step"], float(z["gripper"]),
                       [str(s) for s in z["sources"]], hashes)


def _recorded(ep: Any, family: str, t: int, topics: set[str]) -> Encoded | None:
    """The recorded outputs of step t (`topics`: the episode's topics), or None."""
    if family == "slots" and SLOTS_TOPIC in topics:
        slots = ep.slots(step=t)
        return None if slots is None else Encoded(PerceptionOutput(slots, None, None), None)
    if family == "conv_vae" and latent_topic("conv_vae") in topics:
        return Encoded(PerceptionOutput(None, None, ep.latent("conv_vae", step=t)), None)
    return None


def demo_pairs(run_dir: pathlib.Path, specs: Sequence[RepresentationSpec], camera: str, *,
               backbone: pathlib.Path | None = None, progress: Any = None) -> DemoPairs:
    """Reads the pairs of every complete episode of a demonstration run.

    Raises:
        ValueError: No episodes, a missing camera, or steps without planned chunks.
    """
    paths = open_run(run_dir).episode_paths
    if not paths:
        raise ValueError(f"{run_dir}: no finished demonstration episodes")
    keys = {encoder_key(s): s for s in specs}
    encoders: dict[tuple[str, str, str], FamilyEncoder] = {}
    feats: dict[str, list[np.ndarray]] = {s.name: [] for s in specs}
    joints, targets, episode, steps, grippers = [], [], [], [], []
    for e, path in enumerate(paths):
        with open_episode(path) as ep:
            if camera not in {c.name for c in ep.info.cameras}:
                raise ValueError(f"{path}: no {camera!r} camera")
            records = list(ep.steps())
            topics = set(ep.topics())
            n = len(records) - 1
            encoded: dict[tuple[str, str, str], list[Encoded | None]] = {}
            for key, first in keys.items():
                encoded[key] = [_recorded(ep, key[0], t, topics) for t in range(n)]
                missing = [t for t in range(n) if encoded[key][t] is None]
                if missing:  # the episode's frames encoded in one batch (SOLV binders)
                    if key not in encoders:
                        encoders[key] = family_encoder(first, camera, backbone=backbone)
                    fresh = encoders[key].encode_frames([ep.frame(camera, step=t) for t in missing])
                    for t, got in zip(missing, fresh, strict=True):
                        encoded[key][t] = got
            for t in range(n):
                chunk = records[t + 1].action_chunk
                if chunk is None:
                    raise ValueError(f"{path}: step {t + 1} has no action chunk to learn from")
                for spec in specs:
                    feats[spec.name].append(vector(spec, encoded[encoder_key(spec)][t]))  # type: ignore[arg-type]
                joints.append(records[t].joint_pos[:7])
                targets.append(np.asarray(chunk, np.float32))
                grippers.append(float(records[t + 1].action[7]))
                episode.append(e)
                steps.append(t)
        if progress is not None:
            progress(e + 1, len(paths))
    hashes = {k: v for enc in encoders.values() for k, v in enc.hashes.items()}
    return DemoPairs({k: np.stack(v).astype(np.float32) for k, v in feats.items()},
                     np.array(joints, np.float32), np.stack(targets), np.array(episode), np.array(steps),
                     float(np.median(grippers)), [str(p) for p in paths], hashes)


def split_episodes(n_episodes: int, val_fraction: float, *, seed: int = 0) -> np.ndarray:
    """(E,) True for the validation episodes (the same split for every agent)."""
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_val = min(max(1, int(round(val_fraction * n_episodes))), n_episodes - 1) if n_episodes > 1 else 0
    val = np.zeros(n_episodes, bool)
    val[order[:n_val]] = True
    return val


def train_bc(demos: DemoPairs, spec: RepresentationSpec, *, loop: LoopConfig, out: pathlib.Path,
             hidden: int = 256, val_fraction: float = 0.2, meta: dict[str, Any] | None = None,
             quiet: bool = True) -> list[dict[str, float]]:
    """Trains one BC policy on `spec`'s features; writes `out` and its training run."""
    torch.manual_seed(loop.seed)
    rep = torch.from_numpy(demos.features[spec.name])
    joints, targets = torch.from_numpy(demos.joints), torch.from_numpy(demos.targets)
    val_ep = split_episodes(len(demos.sources), val_fraction)
    is_val = torch.from_numpy(val_ep[demos.episode])
    model = BCPolicy(BCConfig(rep_dim=rep.shape[1], joints=joints.shape[1], chunk=targets.shape[1],
                              hidden=hidden))
    model.set_normalisation(torch.cat([rep, joints], 1)[~is_val], targets[~is_val])
    x, y = model.inputs(rep, joints), model.normalised_targets(targets)
    xt, yt, xv, yv = x[~is_val], y[~is_val], x[is_val], y[is_val]
    out_std = model.out_std

    def step(idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"loss": torch.nn.functional.mse_loss(model.net(xt[idx]), yt[idx])}

    def evaluate() -> dict[str, float]:
        if not len(xv):
            return {}
        pred = model.net(xv)
        rmse = (((pred - yv) * out_std) ** 2).mean().sqrt()
        return {"val/loss": float(torch.nn.functional.mse_loss(pred, yv)), "val/joint_rmse": float(rmse)}

    digest = hashlib.sha256(demos.features[spec.name].tobytes() + demos.targets.tobytes()).hexdigest()
    facts = {"representation": spec.as_dict(), "gripper": demos.gripper, "train_pairs": int(len(xt)),
             "val_pairs": int(len(xv)), "demos": demos.sources[:1] and str(pathlib.Path(demos.sources[0]).parent),
             **(meta or {})}
    return train_loop(model, n_train=len(xt), step_fn=step, eval_fn=evaluate, cfg=loop, out=out,
                      data_hash=digest, meta=facts, quiet=quiet)
