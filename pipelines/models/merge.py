"""Slot merging: agglomerative clustering of slot vectors (cosine distance, complete linkage).

As study A's slot merger: merge to a distance threshold, or to exactly N slots (the policy
uses N = 4). Merged masks are the sums of their members' masks; merged vectors are the
mask-weighted means of their members'.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import pdist


class MergedSlots(NamedTuple):
    """Slots after merging.

    Attributes:
        assignment: (K,) merged-slot index of each original slot, 0..M-1.
        slots: (M, D) merged slot vectors.
        masks: (M, H, W) merged masks (still summing to 1 over M).
    """

    assignment: np.ndarray
    slots: np.ndarray
    masks: np.ndarray


def cluster_slots(slots: np.ndarray, *, num: int | None = None, threshold: float | None = None) -> np.ndarray:
    """Returns (K,) cluster labels 0..M-1 of slot vectors (K, D).

    Args:
        slots: (K, D) slot vectors.
        num: Merge to exactly this many clusters (1 <= num <= K).
        threshold: Or merge until every cluster's complete-linkage cosine distance exceeds it.

    Raises:
        ValueError: Neither or both of num/threshold, or num out of range.
    """
    k = len(slots)
    if (num is None) == (threshold is None):
        raise ValueError("give exactly one of num or threshold")
    if num is not None and not 1 <= num <= k:
        raise ValueError(f"num must be in [1, {k}], got {num}")
    if k == 1:
        return np.zeros(1, dtype=np.int64)
    x = np.asarray(slots, dtype=np.float64)
    x = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    tree = linkage(pdist(x, metric="cosine"), method="complete")
    if num is not None:
        labels = fcluster(tree, t=num, criterion="maxclust")
        if labels.max() < num:  # ties: split the largest clusters until exactly `num`
            labels = _split_to(labels, num)
    else:
        labels = fcluster(tree, t=threshold, criterion="distance")
    _, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64)


def _split_to(labels: np.ndarray, num: int) -> np.ndarray:
    labels = labels.copy()
    while len(np.unique(labels)) < num:
        values, counts = np.unique(labels, return_counts=True)
        biggest = values[np.argmax(counts)]
        member = np.flatnonzero(labels == biggest)[-1]
        labels[member] = labels.max() + 1
    return labels


def merge_slots(
    slots: np.ndarray, masks: np.ndarray, *, num: int | None = None, threshold: float | None = None
) -> MergedSlots:
    """Merges slots (K, D) and their masks (K, H, W); merged slots are ordered by mask area."""
    labels = cluster_slots(slots, num=num, threshold=threshold)
    m = int(labels.max()) + 1
    merged_masks = np.stack([masks[labels == j].sum(axis=0) for j in range(m)])
    area = masks.reshape(len(masks), -1).sum(axis=1)  # (K,)
    vectors = []
    for j in range(m):
        w = area[labels == j]
        w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
        vectors.append((slots[labels == j] * w[:, None]).sum(axis=0))
    order = np.argsort(-merged_masks.reshape(m, -1).sum(axis=1), kind="stable")
    remap = np.empty(m, dtype=np.int64)
    remap[order] = np.arange(m)
    return MergedSlots(remap[labels], np.stack(vectors)[order], merged_masks[order])
