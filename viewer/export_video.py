"""`rolldeck export-video EPISODE -o out.mp4`: one camera of an episode as a video.

Frames come from replay (`analysis.replay`), overlays from `viewer.overlay` (the viewer's
own drawing: segmentation in class colours, slot masks, slot masks labelled with their
affordances), encoding from OpenCV's `VideoWriter` (MPEG-4 part 2, `mp4v`; `.avi` gets
MJPG). The video plays at the episode's control rate, one frame per step, and is written
under a temporary name, then renamed: a killed export leaves no half video.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from analysis.replay import Episode, open_episode
from viewer.errors import ExportError

OVERLAYS = ("segmentation", "slots", "affordances")
CODECS = {".mp4": "mp4v", ".avi": "MJPG", ".webm": "VP80"}
SEGMENTATION_ALPHA = 0.5
MIN_WIDTH = 256
"""Frames are enlarged to at least this width unless a scale is given."""


@dataclasses.dataclass(frozen=True)
class VideoOptions:
    """`rolldeck export-video`.

    Attributes:
        path: The episode file.
        output: The video to write (.mp4 mp4v, .avi MJPG, or .webm VP8 which browsers play).
        camera: Which camera (default: the first recorded).
        overlay: Draw "segmentation", "slots" or "affordances" over the frames (None: plain).
        scale: Enlarge every frame by this integer factor (nearest), so small frames and
            labels stay legible (None: the smallest giving `MIN_WIDTH` pixels).
    """

    path: Path
    output: Path
    camera: str | None = None
    overlay: str | None = None
    scale: int | None = None

    def __post_init__(self) -> None:
        if self.overlay is not None and self.overlay not in OVERLAYS:
            raise ValueError(f"--overlay must be one of {', '.join(OVERLAYS)}, got {self.overlay!r}")
        if self.scale is not None and not 1 <= self.scale <= 16:
            raise ValueError(f"--scale must be in 1..16, got {self.scale}")
        if self.output.suffix not in CODECS:
            raise ValueError(f"{self.output}: the output must end in {' or '.join(CODECS)}")


def video_frame(ep: Episode, camera: str, step: int, overlay: str | None, scale: int) -> np.ndarray:
    """The (H * scale, W * scale, 3) uint8 RGB frame of one step, with its overlay."""
    from analysis import imaging
    from viewer.overlay import colorize_segmentation, segmentation_lut, slot_overlay

    frame = ep.frame(camera, step=step)
    rgb = frame.rgb
    if overlay == "segmentation":
        if frame.segmentation is None:
            raise ExportError(f"{ep.path}: camera {camera!r} recorded no segmentation")
        colours = colorize_segmentation(frame.segmentation, segmentation_lut(ep.info.objects))
        rgb = ((1 - SEGMENTATION_ALPHA) * rgb + SEGMENTATION_ALPHA * colours).astype(np.uint8)
    elif overlay in ("slots", "affordances"):
        slots = ep.slots(step=step)
        if slots is None or slots.camera != camera:
            raise ExportError(f"{ep.path}: no slot masks of camera {camera!r} at step {step}")
        affordances = ep.affordances(step=step) if overlay == "affordances" else None
        return slot_overlay(rgb, slots, affordances, scale=scale)
    return imaging.upscale(rgb, scale)


def export_video(options: VideoOptions) -> tuple[int, Path]:
    """Writes the video; returns (frames written, the video's path).

    Raises:
        ExportError: No such camera, a missing overlay source, or the encoder refused.
        PathNotFoundError, NotAnEpisodeError, CorruptEpisodeError: Bad input.
    """
    import cv2

    from analysis import imaging

    output = options.output
    if not output.parent.is_dir():
        raise ExportError(f"{output.parent}: no such folder for the video")
    with open_episode(options.path) as ep:
        cameras = [c.name for c in ep.info.cameras]
        camera = options.camera or cameras[0]
        if camera not in cameras:
            raise ExportError(f"{ep.path}: no camera {camera!r}; cameras are {', '.join(cameras)}")
        if ep.num_steps == 0:
            raise ExportError(f"{ep.path}: no steps to export")
        width = next(c.width for c in ep.info.cameras if c.name == camera)
        scale = options.scale or imaging.upscale_factor(width, MIN_WIDTH)
        first = video_frame(ep, camera, 0, options.overlay, scale)
        h, w = first.shape[:2]
        tmp = output.with_name(f".{output.stem}.{os.getpid()}{output.suffix}")
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*CODECS[output.suffix]), ep.info.control_hz, (w, h))
        if not writer.isOpened():
            raise ExportError(f"{output}: OpenCV cannot encode {CODECS[output.suffix]} video here")
        try:
            for step in range(ep.num_steps):
                frame = first if step == 0 else video_frame(ep, camera, step, options.overlay, scale)
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            writer.release()
            os.replace(tmp, output)
        except BaseException:
            writer.release()
            tmp.unlink(missing_ok=True)
            raise
        return ep.num_steps, output
