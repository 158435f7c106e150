"""Pixels shared by the viewer, the report thumbnails and the Rerun export.

The one place that turns recorded arrays into pictures: the slot palette, the hard
(argmax) assignment of soft masks, tinting an image by slot, resizing (OpenCV: area
interpolation when shrinking, nearest for label images), mask centroids (image moments)
and a depth colour map. Pure functions over numpy arrays; `bench/imaging_bench.py`
measures them against the numpy/Pillow code they replaced.

Decisions:

* A pixel no slot claims (every weight 0) is `UNASSIGNED` (-1) and is never tinted.
* Label images are resized nearest-neighbour on pixel centres (`resize_labels`, the
  sampling `analysis.metrics.segmentation` scores with); photos with `resize_image`.
"""

from __future__ import annotations

import cv2
import numpy as np

from recorder.records import SLOT_COLOURS

SLOT_PALETTE: np.ndarray = np.array(SLOT_COLOURS, np.uint8)
"""(12, 3) RGB of slot k (mod 12): the same in the viewer, the report and the Rerun export."""
UNASSIGNED = -1
"""Label of a pixel that no slot claims."""


def hard_assignment(masks: np.ndarray) -> np.ndarray:
    """Returns the argmax slot of every pixel of soft masks.

    Args:
        masks: (K, H, W) soft masks (any non-negative weights, float or uint8; K may be 0).

    Returns:
        (H, W) int64 slot index per pixel; `UNASSIGNED` where no slot has weight > 0.
    """
    masks = np.asarray(masks)
    if masks.ndim != 3:
        raise ValueError(f"masks must be (K, H, W), got shape {masks.shape}")
    if masks.shape[0] == 0:
        return np.full(masks.shape[1:], UNASSIGNED, np.int64)
    finite = np.where(np.isfinite(masks), masks, 0) if masks.dtype.kind == "f" else masks
    labels = np.argmax(finite, axis=0).astype(np.int64)
    labels[np.max(finite, axis=0) <= 0] = UNASSIGNED
    return labels


def resize_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resizes a label image to `shape` (H, W) by nearest-neighbour sampling of pixel centres.

    Output pixel (i, j) takes input pixel (floor((i + 0.5) H / H'), floor((j + 0.5) W / W')):
    the sampling the segmentation scores use; any dtype (OpenCV's INTER_NEAREST samples
    from pixel corners and takes no int64).
    """
    h, w = labels.shape
    if (h, w) == tuple(shape):
        return labels
    rows = np.minimum((np.arange(shape[0]) + 0.5) * h / shape[0], h - 1).astype(np.int64)
    cols = np.minimum((np.arange(shape[1]) + 0.5) * w / shape[1], w - 1).astype(np.int64)
    return labels[rows[:, None], cols[None, :]]


def resize_image(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resizes a photo (H, W) or (H, W, C) to `shape` (H, W): area-averaged when shrinking,
    bilinear when enlarging (OpenCV)."""
    h, w = img.shape[:2]
    if (h, w) == tuple(shape):
        return img
    interp = cv2.INTER_AREA if shape[0] * shape[1] < h * w else cv2.INTER_LINEAR
    return cv2.resize(img, (shape[1], shape[0]), interpolation=interp)


def upscale(img: np.ndarray, factor: int) -> np.ndarray:
    """Enlarges an image by an integer factor, every pixel a factor x factor block."""
    if factor <= 1:
        return img
    h, w = img.shape[:2]
    return cv2.resize(img, (w * factor, h * factor), interpolation=cv2.INTER_NEAREST)


def upscale_factor(width: int, min_width: int) -> int:
    """The smallest integer factor that makes `width` at least `min_width`."""
    return max(1, -(-min_width // max(width, 1)))


def tint(rgb: np.ndarray, labels: np.ndarray, *, alpha: float) -> np.ndarray:
    """Blends every labelled pixel with its slot's palette colour.

    Args:
        rgb: (H, W, 3) uint8 image.
        labels: (h, w) slot per pixel (`UNASSIGNED` pixels stay as they are); resized
            (nearest) to the image if its size differs.
        alpha: Opacity of the slot colours, in [0, 1].

    Returns:
        (H, W, 3) uint8: rgb * (1 - alpha) + colour * alpha, rounded.
    """
    labels = resize_labels(np.asarray(labels), rgb.shape[:2])
    free = labels == UNASSIGNED
    colours = SLOT_PALETTE[np.where(free, 0, labels) % len(SLOT_PALETTE)]  # (H, W, 3)
    rgb = np.ascontiguousarray(rgb, np.uint8)
    out = cv2.addWeighted(rgb, 1.0 - alpha, colours, alpha, 0.0)
    if free.any():
        out[free] = rgb[free]
    return out


def slot_centroids(masks: np.ndarray) -> list[tuple[int, float, float, float]]:
    """Returns (slot, x, y, area) for every slot whose hard mask is non-empty.

    The centre of mass (pixels, column x and row y) is the soft mask's, over the pixels
    the slot wins (its image moments m10/m00, m01/m00, summed in one pass with bincount);
    `area` is the fraction of the image it wins.
    """
    masks = np.asarray(masks)
    k_count, h, w = masks.shape
    hard = hard_assignment(masks).ravel()
    won = hard >= 0
    slot = hard[won]
    weight = masks.reshape(k_count, -1)[slot, np.flatnonzero(won)].astype(np.float64)
    rows, cols = np.divmod(np.flatnonzero(won), w)
    m00 = np.bincount(slot, weight, minlength=k_count)
    m10 = np.bincount(slot, weight * cols, minlength=k_count)
    m01 = np.bincount(slot, weight * rows, minlength=k_count)
    area = np.bincount(slot, minlength=k_count) / float(h * w)
    return [(k, float(m10[k] / m00[k]), float(m01[k] / m00[k]), float(area[k]))
            for k in range(k_count) if area[k] > 0 and m00[k] > 0]  # fmt: skip


def colorize_depth(depth: np.ndarray) -> np.ndarray:
    """Maps (H, W) float32 metres (0 = nothing hit) to (H, W, 3) uint8 RGB: near is bright
    in OpenCV's TURBO colour map, nothing hit is black; scaled to the frame's own range."""
    valid = depth > 0
    out = np.zeros(depth.shape + (3,), np.uint8)
    if valid.any():
        lo, hi = float(depth[valid].min()), float(depth[valid].max())
        norm = np.clip((hi - depth) / max(hi - lo, 1e-6), 0.0, 1.0)
        colours = cv2.applyColorMap((40 + 215 * norm).astype(np.uint8), cv2.COLORMAP_TURBO)
        out[valid] = colours[valid][:, ::-1]  # BGR -> RGB
    return out
