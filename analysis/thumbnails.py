"""Worst-frame thumbnails with slot-mask overlays, each tied to a `rolldeck view` command."""

from __future__ import annotations

import base64
import io
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from analysis import imaging
from analysis.replay import open_episode
from recorder.records import AFFORDANCES

THUMB_SIZE = 144


def view_command(run_dir: str, episode_index: int, time_s: float) -> str:
    """The viewer command that opens an episode at a time."""
    return f"rolldeck view {run_dir} --episode {episode_index} --time {time_s:.2f}"


def overlay(rgb: np.ndarray, masks: np.ndarray | None, *, alpha: float = 0.45) -> np.ndarray:
    """RGB with every slot's argmax region tinted in its slot colour (`analysis.imaging`).

    Args:
        rgb: (H, W, 3) uint8.
        masks: (K, H', W') soft masks or None (no overlay).
    """
    if masks is None:
        return rgb
    return imaging.tint(rgb, imaging.hard_assignment(masks), alpha=alpha)


def _png_b64(img: np.ndarray) -> str:
    h, w = img.shape[:2]
    big = imaging.upscale(img, max(1, THUMB_SIZE // max(h, w)))
    buf = io.BytesIO()
    Image.fromarray(big).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def thumbnail(path: str, time_s: float, camera: str | None = None) -> tuple[str, str]:
    """A thumbnail of an episode's frame nearest `time_s`, with slot masks if recorded.

    Args:
        path: Episode file.
        time_s: Simulation time, seconds.
        camera: Camera; None uses the slot set's camera, else "top", else the first.

    Returns:
        (base64 PNG, camera used).
    """
    with open_episode(path) as ep:
        t = int(round(time_s * 1e9))
        slots = ep.slots(time_ns=t)
        names = [c.name for c in ep.info.cameras]
        cam = camera or (slots.camera if slots else ("top" if "top" in names else names[0]))
        frame = ep.frame(cam, time_ns=t)
        masks = slots.masks if slots is not None and slots.camera == cam else None
        return _png_b64(overlay(frame.rgb, masks)), cam


def worst_frames(
    metrics: dict[str, Any], rows_by_path: dict[str, dict[str, Any]], *, limit: int = 12
) -> list[dict[str, Any]]:
    """Chooses the frames to show: lowest object FG-ARI, wrong affordances, failed episodes.

    Args:
        metrics: The `metrics.json` document.
        rows_by_path: Episode path -> its `affordance` rows (targets, probabilities, times).
        limit: At most this many frames of each kind.

    Returns:
        Items with `kind`, `path`, `run`, `episode_index`, `t`, `why` and `view`.
    """
    out: list[dict[str, Any]] = []
    seg_items = []
    for e in metrics["episodes"]:
        for w in (e.get("segmentation") or {}).get("worst", []):
            seg_items.append((w["object_fg_ari"], e, w["t"]))
    for value, e, t in sorted(seg_items, key=lambda x: x[0])[:limit]:
        out.append(_item("low object FG-ARI", e, t, f"object FG-ARI {value:.3f}"))
    aff_items = []
    for path, rows in rows_by_path.items():
        e = next(x for x in metrics["episodes"] if x["path"] == path)
        thresholds = np.full(len(AFFORDANCES), 0.5)
        for yt, yp, t in zip(rows["y_true"], rows["y_prob"], rows["t"], strict=True):
            wrong = [
                a
                for a, y, p, th in zip(AFFORDANCES, yt, yp, thresholds, strict=True)
                if bool(y) != (p >= th)
            ]
            if wrong:
                aff_items.append((len(wrong), e, t, wrong))
    for n, e, t, wrong in sorted(aff_items, key=lambda x: -x[0])[:limit]:
        out.append(_item("wrong affordances", e, t, f"{n} wrong: {', '.join(wrong)}"))
    failed = [e for e in metrics["episodes"] if not e["episode"]["success"]]
    for e in failed[:limit]:
        t = max(0.0, e["episode"]["duration_s"])
        out.append(_item("failed episode", e, t, f"failure, reward {e['episode']['reward']:.1f}"))
    return out


def _item(kind: str, e: dict[str, Any], t: float, why: str) -> dict[str, Any]:
    index = int(e["episode"]["episode_index"])
    return {
        "kind": kind,
        "path": e["path"],
        "run": e["run"],
        "episode_index": index,
        "t": float(t),
        "why": why,
        "view": view_command(str(Path(e["run"])), index, float(t)),
    }
