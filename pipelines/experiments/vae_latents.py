"""vae-objects' annotate stage: copies of the push and goal runs with every model's latent per step.

`annotate_run` writes, per step of each finished episode, one `Latent` per model (mean,
log-variance, reconstruction as uint8) on `/perception/latent/<model>`, each naming the
camera, checkpoint and input it came from; frames, poses and facts are copied as recorded.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib

import numpy as np
import torch

from analysis.replay import open_episode, open_run
from analysis.studies.manifest import VAE_OBJECTS
from pipelines.datasets import FrameSet
from pipelines.errors import PipelineError
from pipelines.experiments.vae_objects import CAMERA, frameset
from pipelines.models.registry import file_hash, load_checkpoint
from pipelines.rollout import scene_parts
from pipelines.training.slots import to_tensors
from pipelines.training.vae import foreground_masks
from recorder.mcap_sink import EpisodeWriter
from recorder.records import Latent, ModelSource
from recorder.run import RunWriter


@torch.no_grad()
def _latents(models: dict[str, tuple[str, torch.nn.Module]], fs: FrameSet, resolution: int,
             hashes: dict[str, str]) -> list[list[Latent]]:
    """Per frame, one Latent per model (mean, log-variance, reconstruction as uint8), each
    saying which camera, checkpoint (`hashes` by model name) and input it came from."""
    out: list[list[Latent]] = [[] for _ in range(len(fs))]
    for kind, (name, net) in models.items():
        x = foreground_masks(fs, resolution) if kind == "mlp" else to_tensors(fs, resolution, 2.0)[0]
        source = ModelSource(name, hashes[name], resolution, resolution, "object_mask" if kind == "mlp" else "rgb")
        res = net(x)
        recon = (res.reconstruction.permute(0, 2, 3, 1).squeeze(-1).numpy() * 255.0).round().astype(np.uint8)
        for i in range(len(fs)):
            out[i].append(Latent(name, res.mean[i].numpy().astype(np.float32),
                                 res.logvar[i].numpy().astype(np.float32), recon[i], camera=CAMERA, source=source))
    return out


def annotate_run(source: pathlib.Path, out: pathlib.Path, checkpoints: dict[str, tuple[str, pathlib.Path]],
                 resolution: int) -> None:
    """Copies every finished episode of `source` into `out` with each model's latent per step
    (skips episodes already there; refuses a folder annotated by other checkpoints)."""
    hashes = {name: file_hash(path) for name, path in checkpoints.values()}
    src = open_run(source)
    writer = RunWriter(out, {"annotated_from": os.path.relpath(source, out),  # from the run folder: it may move
                             "experiment": VAE_OBJECTS,
                             "latents": sorted(hashes), "source_config": (src.manifest or {}).get("config")},
                       resume=True, checkpoints=hashes)
    models = {kind: (name, load_checkpoint(path)[0]) for kind, (name, path) in checkpoints.items()}
    for path in src.episode_paths:
        if (out / path.name).is_file():
            continue
        with open_episode(path) as ep:
            frames = [f for _, f in ep.iter_frames(CAMERA)]
            steps = list(ep.steps())
            if len(frames) != len(steps):
                raise PipelineError(f"{path}: {len(frames)} {CAMERA} frames for {len(steps)} steps")
            latents = _latents(models, frameset(frames, [0] * len(frames), list(range(len(frames))),
                                                 [str(path)]), resolution, hashes)
            info = dataclasses.replace(ep.info, encoder="+".join(name for name, _ in models.values()))
            index = ep.info.episode_index
            with EpisodeWriter(writer.episode_path(index), info, ep.scene, image_format="png",
                               meshes=scene_parts(ep.scene), background=True) as w:
                for i, step in enumerate(steps):
                    w.write_step(step, ep.poses(i), [frames[i]])
                    for latent in latents[i]:
                        w.write_latent(step.sim_time_ns, latent)
                assert ep.summary is not None
                w.finish(ep.summary)
            writer.add_episode(index, ep.summary, ep.info.seed)


def annotate_one(task: tuple[str, str, dict[str, tuple[str, str]], int, bool]) -> str:
    """Annotates one run (source, out, model kind -> (name, checkpoint), resolution, on a
    worker process); returns the folder's name."""
    source, out, checkpoints, resolution, worker = task
    if worker:
        torch.set_num_threads(1)
    annotate_run(pathlib.Path(source), pathlib.Path(out),
                 {k: (name, pathlib.Path(p)) for k, (name, p) in checkpoints.items()}, resolution)
    return pathlib.Path(out).name
