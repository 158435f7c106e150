"""Slot merging for the models: re-exports `analysis.slot_merge`, where the merge lives so
that the segmentation metrics score exactly the merge the policy applies."""

from __future__ import annotations

from analysis.slot_merge import MergedSlots as MergedSlots
from analysis.slot_merge import cluster_slots as cluster_slots
from analysis.slot_merge import merge_by_labels as merge_by_labels
from analysis.slot_merge import merge_slot_set as merge_slot_set
from analysis.slot_merge import merge_slots as merge_slots
