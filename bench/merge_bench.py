"""Slot-merge benchmark: merged-slot segmentation and merge stability, before vs after.

Run: `.venv/bin/python bench/merge_bench.py [EPISODE.mcap ...] [--num 4]`
(default: the two recorded slot fixtures, recordings/pour_perception and
recordings/legacy/v1_pour_perception).

For every recorded slot set, the K slots are merged to `--num` by each method, the merged
masks scored against the true segmentation exactly as `segmentation_section` scores them
(grouped ids, `segmentation_scores`), and the partitions compared frame to frame:

- policy: the `slots` representation's merge (`analysis.slot_merge.merge_slot_set`);
- occupied: `cluster_occupied` (empty slots set aside, cosine on the others);
- occupied+overlap: the same, distance 0.5 cosine + 0.5 (1 - soft mask overlap);
- the two above and the policy's made sticky over time (`TemporalMerge`, margin 0.1).

Prints per method: merged object FG-ARI, FG-ARI, mIoU (means over scored frames), the
fraction of consecutive frames whose partition changes and the distinct partitions, with
the unmerged K slots' figures as the ceiling. Segmentation only: what a merge does to the
policy needs a full `rolldeck experiment bc-pour` run with it.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from analysis.metrics.grouping import GROUPED_KINDS, group_ids, grouping_table
from analysis.metrics.segmentation import segmentation_scores
from analysis.replay import open_episode
from analysis.slot_merge import cluster_slots, merge_by_labels, merge_stability, slot_set_arrays
from analysis.slot_merge_options import TemporalMerge, cluster_occupied

ROOT = Path(__file__).resolve().parents[1] / "recordings"
DEFAULT = (ROOT / "pour_perception" / "episode_0000.mcap",
           ROOT / "legacy" / "v1_pour_perception" / "episode_0000.mcap")  # fmt: skip
KEYS = ("object_fg_ari", "fg_ari", "miou")
Merge = Callable[[np.ndarray, np.ndarray], np.ndarray]


def methods(num: int) -> dict[str, Callable[[], Merge]]:
    """Name -> factory of a fresh (possibly stateful) merge: (slots, masks) -> labels."""
    def policy(s: np.ndarray, m: np.ndarray) -> np.ndarray:
        return cluster_slots(s, num=min(num, len(s)))

    occupied = partial(cluster_occupied, num=num)
    overlap = partial(cluster_occupied, num=num, overlap_weight=0.5)
    return {
        "policy (default)": lambda: policy,
        "occupied": lambda: occupied,
        "occupied+overlap": lambda: overlap,
        "policy, sticky": lambda: TemporalMerge(policy),
        "occupied, sticky": lambda: TemporalMerge(occupied),
        "occupied+overlap, sticky": lambda: TemporalMerge(overlap),
    }


def score(path: Path, num: int) -> dict[str, dict[str, float]]:
    """Method -> figures on one episode (plus "unmerged")."""
    factories = methods(num)
    merges = {name: make() for name, make in factories.items()}
    scores: dict[str, dict[str, list[float]]] = {n: {k: [] for k in KEYS} for n in ["unmerged", *merges]}
    parts: dict[str, list[np.ndarray]] = {n: [] for n in merges}
    seconds = dict.fromkeys(merges, 0.0)
    with open_episode(path) as ep:
        table = grouping_table([(o.instance_id, o.kind) for o in ep.info.objects], kinds=GROUPED_KINDS)
        for t, slot_set in ep.iter_slots():
            ids = group_ids(ep.segmentation(slot_set.camera, time_ns=t), table)
            slots, masks = slot_set_arrays(slot_set)
            for k, v in segmentation_scores(ids, slot_set.masks).items():
                if k in KEYS:
                    scores["unmerged"][k].append(v)
            for name, merge in merges.items():
                start = time.perf_counter()
                labels = merge(slots, masks)
                seconds[name] += time.perf_counter() - start
                merged = merge_by_labels(slots, masks, labels)
                parts[name].append(merged.assignment)
                for k, v in segmentation_scores(ids, merged.masks).items():
                    if k in KEYS:
                        scores[name][k].append(v)
    out: dict[str, dict[str, float]] = {}
    for name, figures in scores.items():
        row = {k: float(np.nanmean(v)) for k, v in figures.items()}
        if name in parts:
            st = merge_stability([parts[name]])
            row.update(changes=st.changes, transitions=st.transitions, partitions=st.partitions,
                       ms_per_frame=1e3 * seconds[name] / max(len(parts[name]), 1))  # fmt: skip
        out[name] = row
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("episodes", nargs="*", type=Path, default=list(DEFAULT))
    parser.add_argument("--num", type=int, default=4, help="merge to this many slots")
    args = parser.parse_args()
    for path in args.episodes:
        rows = score(path, args.num)
        print(f"\n{path} (merged to {args.num})")
        print(f"{'method':26s} {'obj FG-ARI':>10s} {'FG-ARI':>8s} {'mIoU':>7s} {'changes':>9s} {'partitions':>10s} {'ms/frame':>8s}")
        for name, r in rows.items():
            ch = f"{r['changes']}/{r['transitions']}" if "changes" in r else "-"
            pa = str(r["partitions"]) if "partitions" in r else "-"
            ms = f"{r['ms_per_frame']:.3f}" if "ms_per_frame" in r else "-"
            print(f"{name:26s} {r['object_fg_ari']:10.4f} {r['fg_ari']:8.4f} {r['miou']:7.4f} {ch:>9s} {pa:>10s} {ms:>8s}")


if __name__ == "__main__":
    main()
