"""Slot merging: agglomerative clustering of slot vectors (cosine distance, complete linkage).

As study A's slot merger: merge to a distance threshold, or to exactly N slots (the policy
uses N = 4). Merged masks are the sums of their members' masks; merged vectors are the
mask-weighted means of their members'. `merge_slot_set` is the merge exactly as the
`slots` representation applies it to a recorded `SlotSet`, so the segmentation metrics
score the masks the policy's "where" grids are made of.

Lives in `analysis` (it needs only numpy and scipy) so the metrics can use it;
`pipelines.models.merge` re-exports it for the models.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import pdist

from recorder.records import SlotSet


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


def merge_by_labels(slots: np.ndarray, masks: np.ndarray, labels: np.ndarray) -> MergedSlots:
    """Merges slots (K, D) and masks (K, H, W) by cluster labels (K,) 0..M-1.

    Merged masks are member sums, merged vectors member means weighted by mask area (equal
    weights for a cluster of empty masks); merged slots are ordered by mask area, largest
    first (ties keep label order).
    """
    labels = np.asarray(labels, np.int64)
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


def merge_slots(
    slots: np.ndarray, masks: np.ndarray, *, num: int | None = None, threshold: float | None = None
) -> MergedSlots:
    """Merges slots (K, D) and their masks (K, H, W); merged slots are ordered by mask area."""
    return merge_by_labels(slots, masks, cluster_slots(slots, num=num, threshold=threshold))


def slot_set_arrays(slot_set: SlotSet) -> tuple[np.ndarray, np.ndarray]:
    """(K, D) float64 vectors and (K, H, W) float32 masks in [0, 1] of a recorded slot set
    (uint8 masks hold round(255 m))."""
    masks = slot_set.masks.astype(np.float32)
    if slot_set.masks.dtype == np.uint8:
        masks = masks / 255.0
    return slot_set.slots.astype(np.float64), masks


def merge_slot_set(slot_set: SlotSet, num: int) -> MergedSlots:
    """A recorded slot set merged to `min(num, K)` exactly as the `slots` representation does."""
    slots, masks = slot_set_arrays(slot_set)
    return merge_slots(slots, masks, num=min(num, len(slots)))


def partition_key(assignment: np.ndarray) -> tuple[int, ...]:
    """The partition of K slots an assignment (K,) makes, independent of its label names:
    labels renumbered in order of first appearance ((2, 2, 0) and (0, 0, 1) give (0, 0, 1))."""
    seen: dict[int, int] = {}
    return tuple(seen.setdefault(int(a), len(seen)) for a in np.asarray(assignment).ravel())


class MergeStability(NamedTuple):
    """How a merge's partitions change over a sequence of frames.

    Attributes:
        changes: Consecutive frame pairs whose partitions differ.
        transitions: Consecutive frame pairs (frames - 1 per sequence).
        partitions: Distinct partitions seen.
    """

    changes: int
    transitions: int
    partitions: int

    @property
    def change_fraction(self) -> float:
        """changes / transitions; NaN without a transition."""
        return self.changes / self.transitions if self.transitions else float("nan")


def merge_stability(sequences: Iterable[Iterable[np.ndarray]]) -> MergeStability:
    """Partition changes over sequences (e.g. one per camera) of assignments (K,).

    Distinct partitions are counted within each sequence and summed.
    """
    changes = transitions = partitions = 0
    for seq in sequences:
        keys = [partition_key(a) for a in seq]
        changes += sum(a != b for a, b in zip(keys, keys[1:], strict=False))
        transitions += max(len(keys) - 1, 0)
        partitions += len(set(keys))
    return MergeStability(changes, transitions, partitions)
