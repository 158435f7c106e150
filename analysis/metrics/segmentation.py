"""Segmentation quality of predicted slot masks against the simulator's true segmentation.

Pure functions over arrays. Which true ids count (see `recorder.records`):

* `ari` scores every pixel (background 0, table 1, robot 2 and objects 3+ all count).
* `fg_ari` (foreground ARI) scores only pixels whose true id is **>= 2**: background (0)
  and table (1) are excluded, the robot (2) and every object (3+) count.
* `object_fg_ari` scores only pixels whose true id is **>= 3** (objects only; the robot is
  excluded too). This is the figure the perception target (0.85) refers to; `fg_ari` is the
  robot-inclusive figure reported beside it.
* `multi_object_fg_ari` is `object_fg_ari` on frames where at least two objects are
  visible, NaN on the others: with one true cluster ARI is all-or-nothing (one stray pixel
  in another slot scores 0.0 however well the slot fits), so a scene with one object per
  frame says more through `miou`; scenes with 1-3 objects (task `act`) report both.
* `miou` matches slots to the objects (ids >= 3) present in the frame one-to-one with the
  Hungarian algorithm on the IoU of hard (argmax) slot masks, and averages the matched
  IoUs over objects (an object left without a slot scores 0).

Edge cases, decided here and tested:

* A pixel that no slot claims (every mask value 0, or K = 0 slots) gets the label
  `UNASSIGNED` (-1), which counts as one more predicted cluster.
* A score over an empty pixel set (e.g. `object_fg_ari` in a frame without visible
  objects) is NaN: undefined, never 0 or 1. Aggregates skip NaN and count them.
* ARI follows scikit-learn's convention: identical partitions score 1.0, including the
  degenerate case of one true and one predicted cluster; one true cluster against several
  predicted ones scores 0.0 (so a single-object `object_fg_ari` is 1.0 only if a single
  slot covers the whole object).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from analysis.imaging import UNASSIGNED as UNASSIGNED
from analysis.imaging import hard_assignment as hard_assignment
from analysis.imaging import resize_labels as resize_nearest

ROBOT_INCLUSIVE_MIN_ID = 2
"""`fg_ari` counts pixels with true id >= this (robot and objects)."""
OBJECT_MIN_ID = 3
"""`object_fg_ari` and `miou` count pixels with true id >= this (objects only)."""
SPLIT_FRACTION = 0.2
"""An object is *split* when at least two slots each hold this fraction of its pixels."""


def _comb2(x: np.ndarray) -> float:
    x = x.astype(np.float64)
    return float(np.sum(x * (x - 1.0) / 2.0))


def contingency(labels_true: np.ndarray, labels_pred: np.ndarray) -> np.ndarray:
    """Returns the (n_true_clusters, n_pred_clusters) count matrix of two labelings."""
    t = np.asarray(labels_true).ravel()
    p = np.asarray(labels_pred).ravel()
    if t.shape != p.shape:
        raise ValueError(f"label arrays differ in size: {t.shape} vs {p.shape}")
    _, ti = np.unique(t, return_inverse=True)
    _, pi = np.unique(p, return_inverse=True)
    nt = int(ti.max()) + 1 if ti.size else 0
    npred = int(pi.max()) + 1 if pi.size else 0
    table = np.zeros((nt, npred), np.int64)
    np.add.at(table, (ti, pi), 1)
    return table


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index of two labelings of the same items (scikit-learn's definition).

    Args:
        labels_true: (N,) or any shape of integer labels.
        labels_pred: Same size as `labels_true`.

    Returns:
        ARI in [-1, 1]; NaN for zero items; 1.0 when the partitions are identical.
    """
    table = contingency(labels_true, labels_pred)
    n = int(table.sum())
    if n == 0:
        return float("nan")
    sum_ij = _comb2(table)
    sum_a = _comb2(table.sum(axis=1))
    sum_b = _comb2(table.sum(axis=0))
    total = n * (n - 1) / 2.0
    expected = sum_a * sum_b / total if total > 0 else 0.0
    max_index = (sum_a + sum_b) / 2.0
    if max_index == expected:
        return 1.0
    return float((sum_ij - expected) / (max_index - expected))


def iou_matrix(
    true_ids: np.ndarray, pred: np.ndarray, ids: list[int], slots: list[int]
) -> np.ndarray:
    """Returns the (len(ids), len(slots)) IoU of every true id's pixels with every slot's.

    Args:
        true_ids: (H, W) true instance ids.
        pred: (H, W) predicted slot per pixel (`UNASSIGNED` allowed, never a slot).
        ids: The true ids to score (rows).
        slots: The slot indices to score (columns, >= 0).
    """
    out = np.zeros((len(ids), len(slots)), np.float64)
    if not ids or not slots:
        return out
    t = np.asarray(true_ids).ravel()
    p = np.asarray(pred).ravel()
    if t.size and int(t.min()) < 0 or min(ids) < 0:
        raise ValueError("true ids must be non-negative")
    row = np.full(max(int(t.max(initial=0)), max(ids)) + 1, -1, np.int64)
    row[np.asarray(ids)] = np.arange(len(ids))
    col = np.full(max(slots) + 2, -1, np.int64)
    col[np.asarray(slots) + 1] = np.arange(len(slots))
    r = row[t]
    c = col[np.clip(p + 1, 0, col.size - 1)]
    area_r = np.bincount(r[r >= 0], minlength=len(ids)).astype(np.float64)
    area_c = np.bincount(c[c >= 0], minlength=len(slots)).astype(np.float64)
    both = (r >= 0) & (c >= 0)
    inter = np.bincount(r[both] * len(slots) + c[both], minlength=len(ids) * len(slots))
    inter = inter.reshape(len(ids), len(slots)).astype(np.float64)
    union = area_r[:, None] + area_c[None, :] - inter
    np.divide(inter, union, out=out, where=union > 0)
    return out


def match_slots(iou: np.ndarray) -> list[tuple[int, int]]:
    """One-to-one matching of rows (objects) to columns (slots) maximising total IoU.

    Returns:
        (row, column) pairs from `scipy.optimize.linear_sum_assignment`; pairs with IoU 0
        are dropped (such an object counts as unmatched).
    """
    if iou.size == 0:
        return []
    from scipy.optimize import linear_sum_assignment  # ~0.5 s of imports, only when matching

    rows, cols = linear_sum_assignment(iou, maximize=True)
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if iou[r, c] > 0]


def split_and_merged(true_ids: np.ndarray, pred: np.ndarray, ids: list[int]) -> tuple[int, int]:
    """Counts objects split across several slots and objects merged into a shared slot.

    An object is *split* when at least two slots each hold `SPLIT_FRACTION` of its pixels.
    An object is *merged* when the slot holding most of its pixels is also the majority
    slot of another object (unassigned pixels never form a slot).

    Returns:
        (number of split objects, number of merged objects).
    """
    split = 0
    majority: list[int] = []
    for oid in ids:
        slots = pred[true_ids == oid]
        slots = slots[slots != UNASSIGNED]
        if slots.size == 0:
            continue
        values, counts = np.unique(slots, return_counts=True)
        fractions = counts / counts.sum()
        if np.count_nonzero(fractions >= SPLIT_FRACTION) >= 2:
            split += 1
        majority.append(int(values[np.argmax(counts)]))
    shared = {s for s in majority if majority.count(s) > 1}
    merged = sum(1 for s in majority if s in shared)
    return split, merged


def _masked_ari(true_ids: np.ndarray, pred: np.ndarray, keep: np.ndarray) -> float:
    if not keep.any():
        return float("nan")
    return adjusted_rand_index(true_ids[keep], pred[keep])


def segmentation_scores(true_ids: np.ndarray, masks: np.ndarray) -> dict[str, Any]:
    """Scores one frame's slot masks against its true instance segmentation.

    Args:
        true_ids: (H, W) integer instance ids (0 background, 1 table, 2 robot, 3+ objects).
        masks: (K, H', W') soft slot masks; resized (nearest) to (H, W) after the argmax
            if their size differs.

    Returns:
        `ari`, `fg_ari`, `object_fg_ari`, `multi_object_fg_ari`, `miou` (NaN when
        undefined), `robot_iou` (IoU of
        the robot with its best slot, NaN without robot pixels), `n_objects` (objects
        visible), `n_slots_used`, `split`, `merged`, and `matches`: a list of
        (object id, slot index, IoU) of the Hungarian matching.
    """
    true_ids = np.asarray(true_ids).astype(np.int64)
    pred = resize_nearest(hard_assignment(masks), true_ids.shape)
    ids = [int(i) for i in np.unique(true_ids) if i >= OBJECT_MIN_ID]
    slots = list(range(np.asarray(masks).shape[0]))
    iou = iou_matrix(true_ids, pred, ids, slots)
    pairs = match_slots(iou)
    matched = np.zeros(len(ids))
    for r, c in pairs:
        matched[r] = iou[r, c]
    robot = true_ids == ROBOT_INCLUSIVE_MIN_ID
    robot_iou = float("nan")
    if robot.any():
        robot_iou = float(
            iou_matrix(true_ids, pred, [ROBOT_INCLUSIVE_MIN_ID], slots).max(initial=0.0)
        )
    split, merged = split_and_merged(true_ids, pred, ids)
    used = np.unique(pred)
    object_ari = _masked_ari(true_ids, pred, true_ids >= OBJECT_MIN_ID)
    return {
        "ari": _masked_ari(true_ids, pred, np.ones_like(robot)),
        "fg_ari": _masked_ari(true_ids, pred, true_ids >= ROBOT_INCLUSIVE_MIN_ID),
        "object_fg_ari": object_ari,
        "multi_object_fg_ari": object_ari if len(ids) >= 2 else float("nan"),
        "miou": float(matched.mean()) if ids else float("nan"),
        "robot_iou": robot_iou,
        "n_objects": len(ids),
        "n_slots_used": int(np.count_nonzero(used != UNASSIGNED)),
        "split": split,
        "merged": merged,
        "matches": [(ids[r], slots[c], float(iou[r, c])) for r, c in pairs],
    }


def mean_best_overlap(true_ids: np.ndarray, masks: np.ndarray) -> float:
    """mBO: per object (true id >= 3), the IoU of the hard slot that overlaps it most, averaged
    over the frame's objects (each slot may serve several objects, unlike `miou`); NaN
    without objects."""
    true_ids = np.asarray(true_ids).astype(np.int64)
    pred = resize_nearest(hard_assignment(masks), true_ids.shape)
    ids = [int(i) for i in np.unique(true_ids) if i >= OBJECT_MIN_ID]
    if not ids:
        return float("nan")
    iou = iou_matrix(true_ids, pred, ids, list(range(np.asarray(masks).shape[0])))
    return float(iou.max(axis=1, initial=0.0).mean())


def video_object_fg_ari(true_ids: np.ndarray, masks: np.ndarray) -> float:
    """Object FG-ARI over a whole clip: (T, H, W) true ids against (T, K, H, W) slot masks,
    every object pixel of every frame one sample, so a slot index must keep following the
    same object from frame to frame to score 1; NaN without object pixels."""
    true_ids = np.asarray(true_ids).astype(np.int64)
    pred = np.stack([resize_nearest(hard_assignment(m), t.shape) for t, m in zip(true_ids, masks, strict=True)])
    return _masked_ari(true_ids, pred, true_ids >= OBJECT_MIN_ID)
