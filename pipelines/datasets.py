"""Frames for training, read out of recorded runs through the replay API."""

from __future__ import annotations

import dataclasses
import hashlib
import pathlib
from collections.abc import Sequence

import numpy as np
from rich.progress import track

from analysis.metrics.grouping import group_ids, grouping_table
from analysis.replay import open_episode, open_run
from pipelines.errors import PipelineError


@dataclasses.dataclass
class FrameSet:
    """Every frame of one camera across some episodes.

    Attributes:
        rgb: (N, H, W, 3) uint8.
        depth: (N, H, W) float32 metres (0 = nothing hit).
        seg: (N, H, W) int64 scoring ids (instances of grouped kinds merged; see
            `analysis.metrics.grouping`).
        episode: (N,) index of the episode each frame came from (0..E-1).
        step: (N,) step index within its episode.
        sources: E episode file paths.
        affordances: {scoring id -> 5-vector} per episode.
        kinds: {scoring id -> object kind} per episode.
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    sources: list[str]
    affordances: list[dict[int, np.ndarray]]
    kinds: list[dict[int, str]]

    def __len__(self) -> int:
        return len(self.rgb)

    def subset(self, mask: np.ndarray) -> FrameSet:
        return FrameSet(self.rgb[mask], self.depth[mask], self.seg[mask], self.episode[mask],
                        self.step[mask], self.sources, self.affordances, self.kinds)

    def data_hash(self) -> str:
        """sha256 over the frames' pixels and labels (what a checkpoint saw)."""
        digest = hashlib.sha256()
        for array in (self.rgb, self.depth, self.seg):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def split_by_episode(self, val_fraction: float, *, seed: int) -> tuple[FrameSet, FrameSet]:
        """(train, validation) with whole episodes on one side (at least one each)."""
        n = len(self.sources)
        rng = np.random.default_rng(seed)
        order = rng.permutation(n)
        n_val = min(max(1, int(round(val_fraction * n))), n - 1) if n > 1 else 0
        val = np.isin(self.episode, order[:n_val])
        return self.subset(~val), self.subset(val)


def load_frames(run_dirs: Sequence[str | pathlib.Path], camera: str, *, every: int = 1) -> FrameSet:
    """Reads every `every`-th frame of `camera` from the complete episodes of the runs.

    Raises:
        ValueError: No episode, or an episode without that camera.
    """
    rgb, depth, seg, episode, steps, sources, affs, kinds = [], [], [], [], [], [], [], []
    seen = 0  # frames passed so far over all episodes: `every` counts across them
    paths = [p for run_dir in run_dirs for p in open_run(run_dir).episode_paths]
    if not paths:
        raise PipelineError(f"no finished episodes in {', '.join(map(str, run_dirs))}")
    for e, path in enumerate(track(paths, description=f"reading {camera} frames", transient=True)):
        with open_episode(path) as ep:
            if camera not in {c.name for c in ep.info.cameras}:
                raise PipelineError(f"{path}: no {camera!r} camera (has {[c.name for c in ep.info.cameras]})")
            table = grouping_table((o.instance_id, o.kind) for o in ep.info.objects)
            affs.append({table.get(o.instance_id, o.instance_id): np.array(o.affordances, np.float32)
                         for o in ep.info.objects})
            kinds.append({table.get(o.instance_id, o.instance_id): o.kind for o in ep.info.objects})
            sources.append(str(path))
            for k in range(ep.num_steps):
                seen += 1
                if (seen - 1) % every:
                    continue  # decode only the frames that are kept
                frame = ep.frame(camera, step=k)
                if frame.segmentation is None or frame.depth is None:
                    raise PipelineError(f"{path}: {camera} frames lack depth or segmentation")
                rgb.append(frame.rgb)
                depth.append(frame.depth)
                seg.append(group_ids(frame.segmentation.astype(np.int64), table))
                episode.append(e)
                steps.append(k)
    return FrameSet(np.stack(rgb), np.stack(depth), np.stack(seg), np.array(episode),
                    np.array(steps), sources, affs, kinds)
