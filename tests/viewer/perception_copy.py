"""Copies a recorded episode and adds synthetic perception outputs (slots, affordances, latents).

The pipeline does not record perception yet; these copies let the viewer and export tests
see every panel. Slot masks are softened true segmentation groups, so they overlap the
objects they are meant to show.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.replay import open_episode
from recorder.mcap_sink import EpisodeWriter
from recorder.records import (
    FIRST_OBJECT_ID,
    ROBOT_ID,
    AffordancePrediction,
    Latent,
    SlotSet,
)

K_SLOTS = 4
LATENT = "mlp_vae"


def _masks(seg: np.ndarray) -> np.ndarray:
    """(H, W) ids -> (K, H, W) soft masks: background+table, robot, first object, the rest."""
    groups = [
        seg < ROBOT_ID,
        seg == ROBOT_ID,
        seg == FIRST_OBJECT_ID,
        seg > FIRST_OBJECT_ID,
    ]
    logits = np.stack([g.astype(np.float32) * 4.0 for g in groups])  # (K, H, W)
    e = np.exp(logits - logits.max(axis=0, keepdims=True))
    return (e / e.sum(axis=0, keepdims=True)).astype(np.float32)


def write_perception_copy(src: Path, dst: Path, *, camera: str = "front", variants: bool = False) -> Path:
    """Writes `dst` (an episode file) = `src` plus slots, affordances and a latent per step;
    with `variants`, also SOLV-like "temporal" slots (shared masks) whose head says the first
    object rolls where the spatial one says it contains."""
    with open_episode(src) as ep:
        info, scene = ep.info, ep.scene
        with EpisodeWriter(dst, info, scene, image_format="png") as writer:
            frame_iters = {c.name: ep.iter_frames(c.name) for c in info.cameras}
            for i, step in enumerate(ep.steps()):
                frames = tuple(next(frame_iters[c.name])[1] for c in info.cameras)
                writer.write_step(step, ep.poses(i), frames)
                cam_frame = next(f for f in frames if f.camera == camera)
                assert cam_frame.segmentation is not None
                masks = _masks(cam_frame.segmentation)
                writer.write_slots(
                    step.sim_time_ns,
                    SlotSet(
                        camera=camera,
                        slots=np.zeros((K_SLOTS, 16), np.float32),
                        masks=masks,
                        assignment=np.arange(K_SLOTS, dtype=np.int32),
                    ),
                )
                probs = np.full((K_SLOTS, 5), 0.1, np.float32)
                probs[2, 3] = 0.9  # the first object (a cup) "contains"
                probs[3, 1] = 0.6 + 0.3 * np.sin(i / 7.0)  # the rest "roll"
                writer.write_affordances(
                    step.sim_time_ns,
                    AffordancePrediction(
                        camera=camera,
                        slot_ids=np.arange(K_SLOTS, dtype=np.int32),
                        probabilities=probs,
                    ),
                )
                if variants:
                    writer.write_slots(step.sim_time_ns, SlotSet(
                        camera=camera, slots=np.ones((K_SLOTS, 16), np.float32),
                        masks=np.zeros((K_SLOTS, 0, 0), np.uint8), assignment=np.arange(K_SLOTS, dtype=np.int32)),
                        variant="temporal")
                    rolls = np.full((K_SLOTS, 5), 0.1, np.float32)
                    rolls[2, 1] = 0.9
                    writer.write_affordances(step.sim_time_ns, AffordancePrediction(
                        camera=camera, slot_ids=np.arange(K_SLOTS, dtype=np.int32), probabilities=rolls),
                        variant="temporal")
                writer.write_latent(
                    step.sim_time_ns,
                    Latent(
                        name=LATENT,
                        mean=np.asarray(step.joint_pos, np.float32),
                        logvar=np.zeros(7, np.float32),
                        reconstruction=(cam_frame.rgb // 2).astype(np.uint8),
                    ),
                )
            assert ep.summary is not None
            writer.finish(ep.summary)
    return dst
