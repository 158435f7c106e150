"""Segments from depth alone: the self-supervised target of the SOLV spatial binder's mask loss.

No label of the simulator enters: a frame's depth image is split into the supporting plane
(the table, found by RANSAC), what lies beyond it, and the connected pieces that stand above
it, cut apart where depth jumps. For a pinhole camera the inverse depth of a plane is affine
in the pixel coordinates, so the plane is fitted as 1/d = a u + b v + c without intrinsics.

Labels: 0 plane and beyond (background), 2, 3, ... one per piece (the robot is one or a few
pieces; touching objects are one), IGNORE_LABEL for pixels on depth edges and pieces too
small to trust. Ids start at 2 so that `pipelines.training.slots.segments` keeps them.
"""

from __future__ import annotations

import cv2
import numpy as np

IGNORE_LABEL = -1
HEIGHT = 0.003
"""How much closer to the camera than the plane (m) a pixel must be to stand above it."""
EDGE = 0.03
"""Depth jump (m) between neighbouring pixels that separates two pieces."""
MIN_PIXELS = 6
LOW = 0.0001
"""Height above the plane (m) of the pixels a piece may grow into."""
GROW = 3
"""Pixels every piece grows into the low pixels around it."""
RANSAC_TRIES = 64


def fit_plane(depth: np.ndarray, rng: np.random.Generator, *, tolerance: float = 0.002) -> np.ndarray:
    """(3,) plane (a, b, c) of 1/d = a u + b v + c with the most inliers (|d - plane| < tol)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    valid = np.isfinite(depth) & (depth > 0)
    coords = np.stack([u[valid], v[valid], np.ones(valid.sum())], axis=1).astype(np.float64)
    inv = 1.0 / depth[valid].astype(np.float64)
    best, best_count = np.zeros(3), -1
    for _ in range(RANSAC_TRIES):
        pick = rng.choice(len(inv), 3, replace=False)
        try:
            plane = np.linalg.solve(coords[pick], inv[pick])
        except np.linalg.LinAlgError:
            continue
        predicted = coords @ plane
        with np.errstate(divide="ignore"):
            count = int((np.abs(1.0 / predicted - 1.0 / inv) < tolerance).sum())
        if count > best_count:
            best, best_count = plane, count
    predicted = coords @ best
    inliers = np.abs(1.0 / predicted - 1.0 / inv) < tolerance
    if inliers.sum() >= 3:  # refit on every inlier
        best = np.linalg.lstsq(coords[inliers], inv[inliers], rcond=None)[0]
    return best


def depth_segments(depth: np.ndarray, *, seed: int = 0, edge: float = EDGE) -> np.ndarray:
    """(H, W) int labels of one depth image (metres), as the module describes."""
    depth = np.asarray(depth, np.float64)
    h, w = depth.shape
    plane = fit_plane(depth, np.random.default_rng(seed))
    v, u = np.mgrid[0:h, 0:w]
    with np.errstate(divide="ignore"):
        plane_depth = 1.0 / (plane[0] * u + plane[1] * v + plane[2])
    above = (depth < plane_depth - HEIGHT) & (plane_depth > 0) & (depth > 0)
    jump = np.zeros((h, w), bool)
    dx = np.abs(np.diff(depth, axis=1)) > edge
    dy = np.abs(np.diff(depth, axis=0)) > edge
    # mark the nearer side's far neighbour: the edge pixel is the one behind the jump
    jump[:, 1:] |= dx & (depth[:, 1:] > depth[:, :-1])
    jump[:, :-1] |= dx & (depth[:, :-1] > depth[:, 1:])
    jump[1:, :] |= dy & (depth[1:, :] > depth[:-1, :])
    jump[:-1, :] |= dy & (depth[:-1, :] > depth[1:, :])
    cores = (above & ~jump).astype(np.uint8)
    n, comp = cv2.connectedComponents(cores, connectivity=4)
    labels = np.zeros((h, w), np.int64)
    sizes = np.bincount(comp.reshape(-1), minlength=n)
    next_id = 2
    for c in range(1, n):
        piece = comp == c
        labels[piece] = next_id if sizes[c] >= MIN_PIXELS else IGNORE_LABEL
        next_id += int(sizes[c] >= MIN_PIXELS)
    labels[above & jump] = IGNORE_LABEL
    # An object's lowest rows stand less than HEIGHT above the table: every piece grows
    # into the pixels just above the plane next to it (never into another piece).
    low = (depth < plane_depth - LOW) & (labels == 0)
    for _ in range(GROW):
        grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int64)
        labels = np.where(low & (labels == 0) & (grown >= 2), grown, labels)
    return labels


def fill_ignored(labels: np.ndarray) -> np.ndarray:
    """`labels` with every IGNORE_LABEL pixel given its nearest other pixel's label."""
    from scipy import ndimage

    ignored = labels == IGNORE_LABEL
    if not ignored.any() or ignored.all():
        return np.where(ignored, 0, labels)
    _, (rows, cols) = ndimage.distance_transform_edt(ignored, return_indices=True)
    return labels[rows, cols]


MIN_CHROMA = 20.0
"""CIELAB chroma both pieces need for a join by hue: below it hue is noise (greys, the table)."""


def join_by_colour(labels: np.ndarray, rgb: np.ndarray, threshold: float, hue: float = 0.0) -> np.ndarray:
    """`labels` with touching pieces (ids >= 2, 4-neighbours) joined when their median
    CIELAB colours (L in 0-100) lie closer than `threshold`, or (`hue` > 0) when both are
    chromatic (chroma over `MIN_CHROMA`) and their hue angles differ by less than `hue`
    degrees: depth cuts an object where one of its parts hides another (a bowl's front wall
    its inside, a mug its handle), and the parts of one object share its colour, though
    not its shading (a bowl's lit wall and shadowed inside lie ~40 apart in CIELAB, at one
    hue). (H, W, 3) uint8 `rgb` at the labels' size."""
    ids = [int(i) for i in np.unique(labels) if i >= 2]
    if len(ids) < 2 or (threshold <= 0 and hue <= 0):
        return labels
    lab = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2LAB).astype(np.float64)
    lab[..., 0] *= 100.0 / 255.0
    lab[..., 1:] -= 128.0
    colour = {i: np.median(lab[labels == i], axis=0) for i in ids}
    parent = {i: i for i in ids}

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    touching: set[tuple[int, int]] = set()
    for a, b in ((labels[:, 1:], labels[:, :-1]), (labels[1:, :], labels[:-1, :])):
        edge = (a != b) & (a >= 2) & (b >= 2)
        touching |= {(min(x, y), max(x, y)) for x, y in zip(a[edge].tolist(), b[edge].tolist(), strict=True)}
    chroma = {i: float(np.hypot(*c[1:])) for i, c in colour.items()}
    angle = {i: float(np.degrees(np.arctan2(c[2], c[1]))) for i, c in colour.items()}
    for a, b in sorted(touching):
        same_hue = (hue > 0 and min(chroma[a], chroma[b]) > MIN_CHROMA
                    and abs((angle[a] - angle[b] + 180.0) % 360.0 - 180.0) < hue)
        if same_hue or np.linalg.norm(colour[a] - colour[b]) < threshold:
            parent[root(b)] = root(a)
    table = np.arange(int(labels.max()) + 1)
    for i in ids:
        table[i] = root(i)
    out = labels.copy()
    keep = labels >= 0
    out[keep] = table[labels[keep]]
    return out


def depth_segments_batch(depth: np.ndarray, *, filled: bool = False, rgb: np.ndarray | None = None,
                         colour_join: float = 0.0, hue_join: float = 0.0) -> np.ndarray:
    """(N, H, W) labels of (N, H, W) depth images; `filled`: every ignored pixel takes its
    nearest labelled pixel's label (`fill_ignored`), so object rims get a target too;
    `colour_join` or `hue_join` > 0: pieces joined by colour (`join_by_colour`, (N, H, W, 3)
    uint8 `rgb`)."""
    labels = [depth_segments(d, seed=i) for i, d in enumerate(depth)]
    if filled:
        labels = [fill_ignored(x) for x in labels]
    if colour_join > 0 or hue_join > 0:
        if rgb is None:
            raise ValueError("joining depth pieces by colour needs the frames' RGB")
        labels = [join_by_colour(x, c, colour_join, hue_join) for x, c in zip(labels, rgb, strict=True)]
    return np.stack(labels)


__all__ = ["IGNORE_LABEL", "depth_segments", "depth_segments_batch", "fill_ignored", "fit_plane", "join_by_colour", "MIN_CHROMA"]
