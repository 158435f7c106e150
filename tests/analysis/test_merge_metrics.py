"""The merged-slot figures of `segmentation_section`: the K recorded slots merged to 4 as the
policy merges them, scored like the unmerged ones, and the merge's stability over time.

The pour_perception figures are recomputed from the file by a reader with only mcap,
protobuf, numpy and scikit-learn (its own agglomerative clustering, not scipy's).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from sklearn.cluster import AgglomerativeClustering
from sklearn.metrics import adjusted_rand_score

from analysis.aggregate import flat_metrics
from analysis.episode_eval import MERGED_SEG_KEYS, SLOT_SEG_KEYS, EvalOptions, segmentation_section
from analysis.replay import open_episode
from analysis.slot_merge import cluster_slots, merge_slot_set, merge_stability, partition_key

EPISODE = Path(__file__).resolve().parents[2] / "recordings" / "pour_perception" / "episode_0000.mcap"


def _outside_read(path: Path) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], dict[int, np.ndarray], list[int]]:
    """(time, slot vectors, uint8 masks) per slot set, close-camera true ids by time, sphere ids."""
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    slots, seg = [], {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(
            topics=["/perception/slots", "/camera/close/segmentation"]
        ):
            for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                if file.name not in added:
                    added.add(file.name)
                    pool.Add(file)
            msg = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString(message.data)
            if channel.topic == "/perception/slots":
                vectors = np.frombuffer(msg.slots.data, "<f4").reshape(tuple(msg.slots.shape))
                masks = np.frombuffer(msg.masks.data, "u1").reshape(tuple(msg.masks.shape))
                slots.append((message.log_time, vectors, masks))
            else:
                seg[message.log_time] = np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.width)
    objects = json.loads(meta["rolldeck.episode"]["objects"])
    return slots, seg, sorted(o["instance_id"] for o in objects if o["kind"] == "sphere")


@pytest.fixture(scope="module")
def section() -> dict:
    with open_episode(EPISODE) as ep:
        out = segmentation_section(ep)
    assert out is not None
    return out


def test_an_outside_reader_recomputes_the_merged_figures_and_stability(section: dict) -> None:
    slot_sets, seg, spheres = _outside_read(EPISODE)
    obj, merged_obj, partitions = [], [], []
    for t, vectors, masks in slot_sets:
        labels = AgglomerativeClustering(n_clusters=4, metric="cosine", linkage="complete").fit_predict(
            vectors.astype(np.float64)
        )
        merged = np.stack([masks[labels == j].astype(np.float64).sum(axis=0) for j in range(4)])
        true = np.where(np.isin(seg[t], spheres), spheres[0], seg[t]).astype(np.int64).ravel()
        keep = true >= 3
        obj.append(adjusted_rand_score(true[keep], masks.argmax(axis=0).ravel()[keep]))
        merged_obj.append(adjusted_rand_score(true[keep], merged.argmax(axis=0).ravel()[keep]))
        partitions.append(frozenset(frozenset(np.flatnonzero(labels == j)) for j in range(4)))
    changes = sum(a != b for a, b in zip(partitions, partitions[1:], strict=False))
    # the issue's figures: 0.90 unmerged, 0.21 merged to 4
    assert abs(np.mean(obj) - section["object_fg_ari"]) < 1e-9 and round(np.mean(obj), 2) == 0.90
    assert abs(np.mean(merged_obj) - section["merged_object_fg_ari"]) < 1e-9
    assert round(np.mean(merged_obj), 2) == 0.21
    # stability: 2 changes in 60 consecutive pairs, 3 distinct partitions of the 8 slots
    assert (section["merge_changed"], section["merge_transitions"]) == (changes, len(partitions) - 1) == (2, 60)
    assert section["merge_partitions"] == len(set(partitions)) == 3
    assert section["merge_changes"] == pytest.approx(2 / 60)


def test_the_issues_six_assignments_are_label_names_not_partitions() -> None:
    with open_episode(EPISODE) as ep:
        sets = [s for _, s in ep.iter_slots()]
    labels = [tuple(cluster_slots(s.slots.astype(np.float64), num=4).tolist()) for s in sets]
    assert len(sets) == 61 and len(set(labels)) == 6  # scipy's cluster numbering differs ...
    assert len({partition_key(np.asarray(a)) for a in labels}) == 3  # ... over 3 partitions
    # the merge scored is the one the encoder recorded (`SlotSet.assignment`, float32 vectors)
    for s in sets:
        assert partition_key(merge_slot_set(s, 4).assignment) == partition_key(s.assignment)


def test_merged_series_sit_beside_the_slot_series_and_reach_regress(section: dict) -> None:
    n = section["frames"]
    for key in (*SLOT_SEG_KEYS, *MERGED_SEG_KEYS):
        assert len(section["series"][key]) == n
        x = np.asarray(section["series"][key])
        assert section[key] == pytest.approx(x[np.isfinite(x)].mean())
    flat = flat_metrics({"episode": {}, "segmentation": section})
    for key in ("merged_object_fg_ari", "merged_fg_ari", "merged_miou", "merge_changes", "merge_partitions"):
        assert f"segmentation/{key}" in flat


def test_merging_to_k_or_more_changes_nothing() -> None:
    with open_episode(EPISODE) as ep:
        out = segmentation_section(ep, EvalOptions(merge_to=8))
    assert out is not None and out["merge_to"] == 8
    for key in SLOT_SEG_KEYS:  # the same masks, reordered by area: only argmax ties differ
        assert out[f"merged_{key}"] == pytest.approx(out[key], abs=1e-3)
    assert (out["merge_changed"], out["merge_partitions"]) == (0, 1)


def test_partitions_compare_members_not_label_names() -> None:
    assert partition_key(np.array([2, 2, 0, 1])) == partition_key(np.array([0, 0, 3, 1])) == (0, 0, 1, 2)
    seq = [np.array([0, 0, 1]), np.array([1, 1, 0]), np.array([0, 1, 1]), np.array([0, 1, 1])]
    stability = merge_stability([seq, seq[:1]])
    assert (stability.changes, stability.transitions, stability.partitions) == (1, 3, 3)
    assert stability.change_fraction == pytest.approx(1 / 3)
    assert np.isnan(merge_stability([]).change_fraction)
    with pytest.raises(ValueError, match="merge_to"):
        EvalOptions(merge_to=0)


def test_report_shows_merged_figures_and_stability(section: dict) -> None:
    from analysis.report import BatchOptions, compute
    from analysis.report_html import render_html

    results, doc = compute(BatchOptions(progress=False), [EPISODE.parent])
    seg = doc["runs"][0]["segmentation"]
    assert seg["merged_object_fg_ari"] == pytest.approx(section["merged_object_fg_ari"])
    assert (seg["merge_to"], seg["merge_transitions"], seg["merge_partitions"]) == (4, 60, 3.0)
    html = render_html(doc, results, worst=0)
    assert "Merged slots (as the policy merges them)" in html
    assert f"{section['merged_object_fg_ari']:.4g}" in html and f"{2 / 60:.4g}" in html


def test_bc_pour_merged_mask_figures() -> None:
    from analysis.studies.bc_pour_merge import merge_figures, merge_table_html

    doc = merge_figures(EPISODE.parent)
    assert doc is not None and doc["episodes"] == [EPISODE.name] and doc["frames"] == 61
    rows = {r["merge_to"]: r for r in doc["merged"] if r["merge"] == "vector"}
    assert round(doc["unmerged"]["object_fg_ari"], 2) == 0.90 and round(rows[4]["object_fg_ari"], 2) == 0.21
    # the occupied merge keeps the empty slots out of the 4 (bench/merge_bench.py: 0.9255)
    occupied = next(r for r in doc["merged"] if r["merge"] == "occupied")
    assert occupied["merge_to"] == 4 and occupied["object_fg_ari"] > 0.9
    # 3 of the 8 slots are empty: merging to 6 folds them together and loses nothing
    assert rows[6]["object_fg_ari"] == pytest.approx(doc["unmerged"]["object_fg_ari"], abs=1e-3)
    assert (rows[4]["merge_changes"], rows[6]["merge_changes"]) == (pytest.approx(2 / 60), 0.0)
    html = merge_table_html(doc)
    assert "merged to 4" in html and f"{rows[4]['object_fg_ari']:.3f}" in html
    assert "merged to 4 (occupied + overlap merge)" in html and f"{occupied['object_fg_ari']:.3f}" in html
    assert merge_figures(EPISODE.parents[1] / "pour") is None  # no slot masks recorded
    assert merge_table_html(None) == ""
