"""The optional merges of `analysis.slot_merge_options` on the recorded pour_perception slots."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.metrics.grouping import GROUPED_KINDS, group_ids, grouping_table
from analysis.metrics.segmentation import segmentation_scores
from analysis.replay import open_episode
from analysis.slot_merge import cluster_slots, merge_by_labels, merge_stability, slot_set_arrays
from analysis.slot_merge_options import TemporalMerge, cluster_occupied, slot_distances

EPISODE = Path(__file__).resolve().parents[2] / "recordings" / "pour_perception" / "episode_0000.mcap"


@pytest.fixture(scope="module")
def frames() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(vectors, masks in [0, 1], grouped true ids) of every slot set."""
    with open_episode(EPISODE) as ep:
        table = grouping_table([(o.instance_id, o.kind) for o in ep.info.objects], kinds=GROUPED_KINDS)
        return [(*slot_set_arrays(s), group_ids(ep.segmentation(s.camera, time_ns=t), table))
                for t, s in ep.iter_slots()]  # fmt: skip


def _figures(frames, merge) -> tuple[float, int, int]:
    ari, parts = [], []
    for slots, masks, ids in frames:
        labels = merge(slots, masks)
        assert sorted(set(labels.tolist())) == [0, 1, 2, 3]  # exactly 4 clusters, every frame
        merged = merge_by_labels(slots, masks, labels)
        ari.append(segmentation_scores(ids, merged.masks)["object_fg_ari"])
        parts.append(labels)
    st = merge_stability([parts])
    return float(np.nanmean(ari)), st.changes, st.partitions


def test_setting_empty_slots_aside_recovers_the_unmerged_segmentation(frames) -> None:
    policy = _figures(frames, lambda s, m: cluster_slots(s, num=4))
    occupied = _figures(frames, lambda s, m: cluster_occupied(s, m, num=4, overlap_weight=0.5))
    assert round(policy[0], 2) == 0.21 and policy[1:] == (2, 3)
    assert occupied[0] > 0.9 and occupied[1] <= policy[1]  # 0.9255, 2 changes in 60
    sticky = _figures(frames, TemporalMerge(lambda s, m: cluster_occupied(s, m, num=4)))
    assert sticky[0] > 0.89 and sticky[1:] == (0, 1)  # one partition all episode


def test_empty_slots_join_the_largest_cluster_and_fill_spare_ones() -> None:
    rng = np.random.default_rng(0)
    slots = rng.normal(size=(5, 8))
    slots[2] = slots[1] + 0.01 * rng.normal(size=8)  # 1 and 2 alike: they merge first
    masks = np.zeros((5, 4, 4))
    masks[0, :3] = 1.0  # 12 pixels
    masks[1, 3, :2] = 1.0
    masks[2, 3, 2:] = 1.0  # slots 3 and 4 empty
    labels = cluster_occupied(slots, masks, num=2)
    assert labels[3] == labels[4] == labels[0] and labels[1] == labels[2] != labels[0]
    labels = cluster_occupied(slots, masks, num=4)  # 3 occupied: the empties fill the 4th
    assert len(set(labels[:3].tolist())) == 3 and labels[3] == labels[4] not in labels[:3]
    with pytest.raises(ValueError, match="num"):
        cluster_occupied(slots, masks, num=6)
    d = slot_distances(slots, masks, overlap_weight=0.5)
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0) and d[1, 2] >= 0.5  # disjoint masks
