"""Short clips of a report's worst episodes, embedded in report.html as WebM data URIs.

The worst episodes are the lowest-reward ones (failures first); each clip is the episode's
first camera, RGB beside its true segmentation tinted over it, enlarged to at least
`MIN_WIDTH` pixels, at the control rate, encoded with OpenCV's VideoWriter as VP8 WebM
(Chromium and Firefox play it in a `<video>`; OpenCV decodes it back). Long episodes are
sampled evenly down to `MAX_FRAMES` frames, and the caption says so.
"""

from __future__ import annotations

import base64
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from analysis import imaging
from analysis.replay import open_episode

CLIPS = 3
"""How many of the worst episodes get a clip."""
MAX_FRAMES = 120
"""Frames of a clip at most (12 s at 10 Hz)."""
MIN_WIDTH = 192
SEGMENTATION_ALPHA = 0.5


def worst_episodes(doc: dict[str, Any], k: int = CLIPS) -> list[dict[str, Any]]:
    """The k evaluated episodes of a metrics document with the lowest reward, failures first."""
    done = [e for e in doc.get("episodes", []) if e.get("status") == "ok" and e.get("episode")]
    done.sort(key=lambda e: (bool(e["episode"].get("success")), float(e["episode"].get("reward", 0.0))))
    return done[:k]


def clip_steps(num_steps: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """The steps a clip shows: all of them, or `max_frames` spread evenly over the episode."""
    if num_steps <= max_frames:
        return np.arange(num_steps)
    return np.unique(np.linspace(0, num_steps - 1, max_frames).round().astype(int))


def clip_frame(rgb: np.ndarray, segmentation: np.ndarray | None, scale: int) -> np.ndarray:
    """RGB beside RGB tinted with the segmentation (ids as palette colours), enlarged."""
    left = imaging.upscale(rgb, scale)
    if segmentation is None:
        return left
    labels = np.asarray(segmentation, np.int64)
    right = imaging.upscale(imaging.tint(rgb, labels, alpha=SEGMENTATION_ALPHA), scale)
    return np.concatenate([left, right], axis=1)


def episode_clip(path: str | Path) -> tuple[bytes, dict[str, Any]]:
    """The WebM clip of one episode and what it shows (camera, frames, steps, fps)."""
    import cv2

    with open_episode(path) as ep:
        camera = ep.info.cameras[0]
        framed = ep.frame_steps()  # every step unless recorded with frame_every
        steps = framed[clip_steps(len(framed))]
        scale = imaging.upscale_factor(camera.width, MIN_WIDTH)
        fps = float(ep.info.control_hz) * len(steps) / max(ep.num_steps, 1)
        with tempfile.TemporaryDirectory(prefix="rolldeck-clip-") as tmp:
            out = os.path.join(tmp, "clip.webm")
            writer = None
            try:
                for step in steps:
                    frame = ep.frame(camera.name, step=int(step))
                    img = clip_frame(frame.rgb, frame.segmentation, scale)
                    if writer is None:
                        h, w = img.shape[:2]
                        writer = cv2.VideoWriter(out, cv2.VideoWriter_fourcc(*"VP80"), fps, (w, h))
                    writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            finally:
                if writer is not None:
                    writer.release()
            data = Path(out).read_bytes() if writer is not None else b""
    return data, {"camera": camera.name, "frames": len(steps), "steps": ep.num_steps, "fps": fps}


def clips_html(doc: dict[str, Any], k: int = CLIPS) -> str:
    """The report's "Worst episodes as video" section ("" when nothing was evaluated)."""
    from analysis.formatting import esc

    items = worst_episodes(doc, k)
    if not items:
        return ""
    out = ["<h2>Worst episodes as video</h2><p class=\"note\">the lowest-reward episodes, "
           "failures first: RGB and the true segmentation over it (left, right).</p>"]  # fmt: skip
    for e in items:
        data, facts = episode_clip(e["path"])
        if not data:
            continue
        ep = e["episode"]
        sampled = "" if facts["frames"] == facts["steps"] else f", {facts['frames']} of {facts['steps']} steps"
        b64 = base64.b64encode(data).decode("ascii")
        out.append(
            f'<figure><video controls loop muted autoplay playsinline '
            f'src="data:video/webm;base64,{b64}"></video><figcaption>{esc(Path(e["path"]).name)} '
            f"seed {esc(ep.get('seed'))}: {'success' if ep.get('success') else 'failure'}, reward "
            f"{float(ep.get('reward', 0.0)):.1f} ({esc(facts['camera'])}{sampled})</figcaption></figure>"
        )  # fmt: skip
    return "".join(out)
