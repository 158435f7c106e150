"""Copies of recorded episodes with synthetic perception outputs, for tests and benchmarks.

Until the perception models record their outputs, the analysis code is exercised on copies
of real episodes whose slot masks are derived from the *true* segmentation plus noise
(a noisy oracle), whose affordance probabilities are the true labels blurred toward 0.5,
and whose VAE latents are random. The copies carry `encoder = "synthetic-oracle"` so a
report can never pass them off as a model's results.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from analysis.replay import open_episode
from recorder.mcap_sink import EpisodeWriter
from recorder.records import AffordancePrediction, EpisodeInfo, Latent, SlotSet

SYNTHETIC_ENCODER = "synthetic-oracle"


def oracle_masks(
    seg: np.ndarray, num_slots: int, rng: np.random.Generator, *, noise: float
) -> np.ndarray:
    """Soft (K, H, W) masks: slot k owns the k-th true id present; `noise` flips pixels.

    Ids beyond K - 1 share the last slot. A fraction `noise` of the pixels get their mass
    on a random slot instead.
    """
    ids = np.unique(seg)
    h, w = seg.shape
    owner = np.zeros((h, w), np.int64)
    for k, oid in enumerate(ids):
        owner[seg == oid] = min(k, num_slots - 1)
    flip = rng.random((h, w)) < noise
    owner[flip] = rng.integers(0, num_slots, int(flip.sum()))
    masks = np.full((num_slots, h, w), 0.02 / max(num_slots - 1, 1), np.float32)
    np.put_along_axis(masks, owner[None], 0.98, axis=0)
    return masks / masks.sum(axis=0, keepdims=True)


def copy_with_perception(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    camera: str = "top",
    num_slots: int = 8,
    noise: float = 0.05,
    affordance_noise: float = 0.2,
    latent_dim: int = 7,
    nan_latent_steps: tuple[int, ...] = (),
    seed: int = 0,
    finish: bool = True,
) -> Path:
    """Rewrites episode `src` to `dst` with slot sets, affordances and latents at every step.

    Args:
        src: A finished episode.
        dst: The new file (must not exist).
        camera: Camera the perception outputs refer to.
        num_slots: K.
        noise: Fraction of pixels assigned to a random slot.
        affordance_noise: Std of the Gaussian noise added to the 0/1 labels (then clipped).
        latent_dim: Size of the synthetic VAE latent "mlp_vae".
        nan_latent_steps: Steps whose latent mean is NaN (edge-case tests).
        seed: Seed of the noise.
        finish: Finish the copy (False leaves a `.partial` file).

    Returns:
        The written path (`dst`, or its `.partial` name when not finished).
    """
    rng = np.random.default_rng(seed)
    dst = Path(dst)
    with open_episode(src) as ep:
        if ep.summary is None:
            raise ValueError(f"{src}: episode never finished")
        info = dataclasses.replace(ep.info, encoder=SYNTHETIC_ENCODER)
        writer = EpisodeWriter(dst, info, ep.scene)
        with writer:
            for i, step in enumerate(ep.steps()):
                frames = tuple(ep.frame(c.name, step=i) for c in info.cameras)
                writer.write_step(step, ep.poses(i), frames)
                seg = next(f.segmentation for f in frames if f.camera == camera)
                if seg is None:
                    continue
                t = step.sim_time_ns
                masks = oracle_masks(seg, num_slots, rng, noise=noise)
                slots = rng.normal(size=(num_slots, 16)).astype(np.float32)
                writer.write_slots(t, SlotSet(camera, slots, masks))
                writer.write_affordances(
                    t, _affordances(info, camera, seg, num_slots, rng, affordance_noise)
                )
                mean = rng.normal(size=latent_dim).astype(np.float32)
                if i in nan_latent_steps:
                    mean[0] = np.nan
                recon = (seg >= 3).astype(np.float32) * 0.9 + 0.05
                writer.write_latent(
                    t,
                    Latent(
                        "mlp_vae",
                        mean,
                        np.full(latent_dim, -1.0, np.float32),
                        recon.astype(np.float32),
                    ),
                )
            if finish:
                writer.finish(ep.summary)
                return dst
    return dst.with_name(dst.name + ".partial")


def _affordances(
    info: EpisodeInfo,
    camera: str,
    seg: np.ndarray,
    num_slots: int,
    rng: np.random.Generator,
    noise: float,
) -> AffordancePrediction:
    objects = {o.instance_id: o.affordances for o in info.objects}
    probs = np.zeros((num_slots, 5), np.float32)
    for k, oid in enumerate(np.unique(seg)[:num_slots]):
        probs[k] = objects.get(int(oid), (0, 0, 0, 0, 0))
    probs = np.clip(probs + rng.normal(scale=noise, size=probs.shape), 0.0, 1.0).astype(np.float32)
    return AffordancePrediction(camera, np.arange(num_slots, dtype=np.int32), probs)
