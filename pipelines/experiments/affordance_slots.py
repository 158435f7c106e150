"""Every row's slots into copies of recorded `act` runs (the affordances experiment's annotate stage).

Per frame of the encoded camera: SOLV's spatial slots with their masks on `/perception/slots`
(and the 8 -> 4 merge), its temporal-binder and OAcE slots as the variants "temporal" and
"oace" (`pipelines.solv_encoder`), an untrained CNN's features pooled over each spatial mask
as "random_cnn" (shared masks), and the mask-supervised model's own slots and masks as
"supervised". Frames, poses and facts are copied as they were recorded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib

import numpy as np
import torch
from torch.nn import functional as F

from analysis.replay import open_episode, open_run
from pipelines.errors import PipelineError
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.representations import RandomCNN
from pipelines.rollout import scene_parts
from pipelines.solv_encoder import SolvEncoder
from pipelines.training.slots import depth_conditioning
from recorder.mcap_sink import EpisodeWriter
from recorder.records import ModelSource, SlotSet
from recorder.run import RunWriter


class RowEncoders:
    """The frozen models of every row.

    Args:
        camera: The camera encoded.
        paths: Checkpoints "solv_spatial", "temporal_binder", "oace", "supervised".
        iterations: The spatial binder's binding iterations (None: as trained).
        solv_only: Only SOLV's rows (spatial, temporal, OAcE): the slot-iterations ablation.
    """

    def __init__(self, camera: str, paths: dict[str, pathlib.Path], *, iterations: int | None = None,
                 solv_only: bool = False) -> None:
        self.camera = camera
        self.solv = SolvEncoder(camera, paths, iterations=iterations)
        self.solv_only = solv_only
        if solv_only:
            self.hashes = dict(self.solv.hashes)
            return
        self.supervised, _ = load_checkpoint(paths["supervised"], expect="slots")
        self.supervised.eval()
        torch_state = torch.random.get_rng_state()
        self.cnn = RandomCNN().cnn
        torch.random.set_rng_state(torch_state)
        digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in self.cnn.parameters()))
        self.hashes = {**self.solv.hashes, "supervised": file_hash(paths["supervised"]),
                       "random_cnn": digest.hexdigest()}

    def _source(self, model: str, size: int) -> ModelSource:
        return ModelSource(model, self.hashes[model], size, size, "rgb")

    @torch.no_grad()
    def episode(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> list[tuple[SlotSet, dict[str, SlotSet]]]:
        """Per frame of a whole episode's (N, H, W, 3) frames (and (N, H, W) depth frames, for
        a depth-conditioned binder): the spatial set and the variants' sets by name, every
        model batched over the episode."""
        size = self.solv.resolution
        x = torch.from_numpy(np.array(rgb)).permute(0, 3, 1, 2).float() / 255.0
        if x.shape[-1] != size:
            x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True)
        frame_size = tuple(rgb.shape[1:3])
        segments = self.solv.segments(depth, x)  # the depth segmenter runs once per frame, for both binders
        solv = self.solv.episode(x, frame_size, segments=segments)  # type: ignore[arg-type]
        if self.solv_only:
            return [(spatial, {"temporal": temporal, "oace": oace}) for spatial, oace, temporal in solv]
        masks = torch.from_numpy(np.stack([s.masks for s, _, _ in solv]).astype(np.float32) / 255.0)
        features = self.cnn(x)  # (N, C, h, w)
        weights = F.adaptive_avg_pool2d(masks, features.shape[-2:])  # (N, K, h, w)
        weights = weights / weights.sum(dim=(2, 3), keepdim=True).clamp(min=1e-6)
        pooled = torch.einsum("nkhw,nchw->nkc", weights, features).numpy().astype(np.float32)
        if segments is None and depth is not None:
            segments = depth_conditioning(depth, self.supervised.config, x)
        sup = self.supervised(x, segments)
        sup_masks = sup.masks
        if sup_masks.shape[-2:] != frame_size:
            sup_masks = F.interpolate(sup_masks, size=frame_size, mode="bilinear")
        sup_quantised = np.round(sup_masks.numpy() * 255.0).astype(np.uint8)
        out = []
        for i, (spatial, oace, temporal) in enumerate(solv):
            shared = np.zeros((len(pooled[i]), 0, 0), np.uint8)
            out.append((spatial, {
                "temporal": temporal, "oace": oace,
                "random_cnn": SlotSet(self.camera, pooled[i], shared, spatial.assignment,
                                      self._source("random_cnn", size)),
                "supervised": SlotSet(self.camera, sup.slots[i].numpy().astype(np.float32), sup_quantised[i], None,
                                      self._source("supervised", size))}))
        return out


def annotate_run(source: pathlib.Path, out: pathlib.Path, encoders: RowEncoders, *, experiment: str) -> None:
    """Copies every finished episode of `source` into `out` with every row's slots (skips
    episodes already there; refuses a folder annotated by other checkpoints)."""
    src = open_run(source)
    writer = RunWriter(out, {"annotated_from": os.path.relpath(source, out),  # from the run folder: it may move
                             "experiment": experiment,
                             "rows": sorted(encoders.hashes), "source_config": (src.manifest or {}).get("config"),
                             "iterations": encoders.solv.iterations},
                       resume=True, checkpoints=encoders.hashes)
    camera = encoders.camera
    for path in src.episode_paths:
        if (out / path.name).is_file():
            continue
        with open_episode(path) as ep:
            cameras = [c.name for c in ep.info.cameras]
            if camera not in cameras:
                raise PipelineError(f"{path}: no {camera!r} camera to encode")
            info = dataclasses.replace(ep.info, encoder="solv" if encoders.solv_only else "solv+supervised+random_cnn")
            index = ep.info.episode_index
            with EpisodeWriter(writer.episode_path(index), info, ep.scene, image_format="png",
                               meshes=scene_parts(ep.scene), background=True) as w:
                steps = list(ep.steps())
                frames = [[ep.frame(cam, step=i) for cam in cameras] for i in range(len(steps))]
                shown = [f[cameras.index(camera)] for f in frames]
                depth = np.stack([f.depth for f in shown]) if all(f.depth is not None for f in shown) else None
                encoded = encoders.episode(np.stack([f.rgb for f in shown]), depth)
                for i, step in enumerate(steps):
                    w.write_step(step, ep.poses(i), frames[i])
                    spatial, variants = encoded[i]
                    w.write_slots(step.sim_time_ns, spatial)
                    for variant, slot_set in variants.items():
                        w.write_slots(step.sim_time_ns, slot_set, variant=variant)
                assert ep.summary is not None
                w.finish(ep.summary)
            writer.add_episode(index, ep.summary, ep.info.seed)


__all__ = ["RowEncoders", "annotate_run"]
