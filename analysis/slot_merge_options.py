"""Alternative slot merges, offered as options beside the policy's (`analysis.slot_merge`).

Scored by `bench/merge_bench.py`; `merge_named` applies one by name ("vector": the
policy's; "occupied": `cluster_occupied` with mask overlap), as the `slots_occupied`
representation and the `merged_*` figures with `EvalOptions(merge="occupied")` do.

* `cluster_occupied`: merge only the slots that hold pixels. The policy's merge clusters
  all K vectors, and a slot model's empty slots (no pixels: the same learned vector,
  cosine distance ~0) use up clusters of their own while the slots that do hold objects
  are merged together. Here slots holding less than `min_area` of the image are set
  aside; the others are merged to `num` clusters (or kept apart when there are at most
  `num` of them) on a distance mixing cosine distance and soft-mask overlap; the empty
  slots then fill the clusters left over, or join the cluster with the most mask mass
  (the background: they add next to nothing to its mask nor, area-weighted, to its
  vector; a fixed home keeps them from flipping the partition frame to frame).
* `TemporalMerge`: any frame merge made sticky over time: a frame keeps the previous
  frame's partition unless the new one is better by `margin` in complete-linkage cost.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from analysis.slot_merge import (
    MergedSlots,
    cluster_slots,
    merge_by_labels,
    merge_slot_set,
    slot_set_arrays,
)
from recorder.records import SlotSet

MERGES = ("vector", "occupied")
"""Merges by name (`merge_named`)."""
OCCUPIED_OVERLAP = 0.5
"""Weight of mask overlap in the "occupied" merge's distance (`bench/merge_bench.py`)."""
MIN_AREA = 0.01
"""A slot holding less than this fraction of the image's mask mass counts as empty."""


def _cosine(slots: np.ndarray) -> np.ndarray:
    x = np.asarray(slots, np.float64)
    x = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    return np.clip(1.0 - x @ x.T, 0.0, 2.0)


def _overlap_distance(masks: np.ndarray) -> np.ndarray:
    """(K, K) 1 - soft overlap: sum of min(m_i, m_j) over the smaller mask's mass."""
    m = np.asarray(masks, np.float64).reshape(len(masks), -1)
    area = np.maximum(m.sum(axis=1), 1e-12)
    inter = np.minimum(m[:, None, :], m[None, :, :]).sum(axis=2)
    return 1.0 - inter / np.minimum(area[:, None], area[None, :])


def slot_distances(slots: np.ndarray, masks: np.ndarray, *, overlap_weight: float) -> np.ndarray:
    """(K, K) (1 - w) cosine distance + w (1 - soft mask overlap), zero diagonal."""
    d = (1.0 - overlap_weight) * _cosine(slots)
    if overlap_weight:
        d = d + overlap_weight * _overlap_distance(masks)
    np.fill_diagonal(d, 0.0)
    return (d + d.T) / 2.0


def cluster_occupied(
    slots: np.ndarray, masks: np.ndarray, *, num: int, min_area: float = MIN_AREA,
    overlap_weight: float = 0.0,
) -> np.ndarray:  # fmt: skip
    """(K,) labels 0..num-1 (num <= K) merging the occupied slots, the empty ones set aside.

    Args:
        slots: (K, D) slot vectors.
        masks: (K, H, W) soft masks in [0, 1] summing to 1 over K.
        num: Clusters wanted (1 <= num <= K).
        min_area: Fraction of the mask mass below which a slot is empty.
        overlap_weight: Weight of (1 - soft mask overlap) in the distance, in [0, 1].
    """
    k = len(slots)
    if not 1 <= num <= k:
        raise ValueError(f"num must be in [1, {k}], got {num}")
    area = np.asarray(masks, np.float64).reshape(k, -1).sum(axis=1)
    full = np.flatnonzero(area >= min_area * max(area.sum(), 1e-12))
    empty = np.setdiff1d(np.arange(k), full)
    if len(full) == 0:
        return cluster_slots(slots, num=num)
    labels = np.full(k, -1, np.int64)
    if len(full) <= num:
        labels[full] = np.arange(len(full))
        spare = num - len(full)
        if spare and len(empty):
            labels[empty] = len(full) + cluster_slots(slots[empty], num=min(spare, len(empty)))
    else:
        d = slot_distances(slots[full], masks[full], overlap_weight=overlap_weight)
        tree = linkage(squareform(d, checks=False), method="complete")
        labels[full] = _exactly(fcluster(tree, t=num, criterion="maxclust"), num)
    rest = np.flatnonzero(labels < 0)
    if len(rest):  # join the cluster with the most mask mass
        mass = np.bincount(labels[full], weights=area[full])
        labels[rest] = int(np.argmax(mass))
    _, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64)


def _exactly(labels: np.ndarray, num: int) -> np.ndarray:
    labels = labels.copy()
    while len(np.unique(labels)) < num:  # ties: split the largest cluster
        values, counts = np.unique(labels, return_counts=True)
        labels[np.flatnonzero(labels == values[np.argmax(counts)])[-1]] = labels.max() + 1
    return labels - labels.min()


def partition_cost(labels: np.ndarray, distances: np.ndarray) -> float:
    """Complete-linkage cost of a partition: its largest within-cluster distance."""
    same = labels[:, None] == labels[None, :]
    return float(distances[same].max(initial=0.0))


class TemporalMerge:
    """A frame merge made sticky: keep the last partition unless the new one is cheaper.

    Args:
        merge: (slots, masks) -> labels, the frame merge (e.g. `cluster_occupied`).
        margin: The new partition replaces the kept one only when its complete-linkage
            cosine cost is lower by more than this.
    """

    def __init__(self, merge: Callable[[np.ndarray, np.ndarray], np.ndarray], *, margin: float = 0.1) -> None:
        self.merge = merge
        self.margin = margin
        self._last: np.ndarray | None = None

    def __call__(self, slots: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(K,) labels of this frame."""
        new = self.merge(slots, masks)
        last = self._last
        if last is not None and len(last) == len(new) and last.max() == new.max():
            d = _cosine(slots)
            if partition_cost(last, d) <= partition_cost(new, d) + self.margin:
                new = last
        self._last = new
        return new


def merge_named(slot_set: SlotSet, num: int, merge: str = "vector") -> MergedSlots:
    """A recorded slot set merged to `min(num, K)` by the merge called `merge` (`MERGES`).

    Raises:
        ValueError: Unknown merge name.
    """
    if merge == "vector":
        return merge_slot_set(slot_set, num)
    if merge != "occupied":
        raise ValueError(f"merge must be one of {', '.join(MERGES)}, got {merge!r}")
    vectors, masks = slot_set_arrays(slot_set)
    labels = cluster_occupied(vectors, masks, num=min(num, len(vectors)), overlap_weight=OCCUPIED_OVERLAP)
    return merge_by_labels(vectors, masks, labels)
