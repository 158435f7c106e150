"""Copies a recorded episode with other metadata (e.g. a hostile policy name) for the viewer tests."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from analysis.replay import open_episode
from recorder.mcap_sink import EpisodeWriter


def write_metadata_copy(src: Path, dst: Path, **info: object) -> Path:
    """Writes `dst` (an episode file) = `src` with `EpisodeInfo` fields replaced by `info`.

    `src` must carry a frame of every camera at every step (as the committed pour episodes do).
    """
    with open_episode(src) as ep:
        new_info = dataclasses.replace(ep.info, **info)  # type: ignore[arg-type]
        with EpisodeWriter(dst, new_info, ep.scene) as writer:
            frame_iters = {c.name: ep.iter_frames(c.name) for c in new_info.cameras}
            for i, step in enumerate(ep.steps()):
                frames = tuple(next(frame_iters[c.name])[1] for c in new_info.cameras)
                writer.write_step(step, ep.poses(i), frames)
            assert ep.summary is not None
            writer.finish(ep.summary)
    return dst
