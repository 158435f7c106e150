"""Every metric of one recorded episode, read through replay and fed to `analysis.metrics`.

`evaluate_episode` is the unit of work the batch runner (processes or Ray) distributes:
a top-level function of a path and a frozen options object, returning a JSON-ready dict.
Nothing in its result comes from anywhere but the recording.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from analysis.errors import AnalysisError
from analysis.metrics import affordance as aff_metrics
from analysis.metrics.episode import FIRST_EVENT_PREFIXES, action_smoothness, first_event_time
from analysis.metrics.grouping import GROUPED_KINDS, group_ids, grouping_table, object_counts
from analysis.metrics.latent import bce_sum, latent_statistics
from analysis.metrics.segmentation import OBJECT_MIN_ID, segmentation_scores
from analysis.replay import Episode, open_episode
from analysis.slot_merge import merge_stability
from analysis.slot_merge_options import MERGES, merge_named
from recorder import schema
from recorder.errors import RecorderError
from recorder.records import AFFORDANCES, Latent, ModelSource, SlotSet

SLOT_SEG_KEYS: tuple[str, ...] = ("ari", "fg_ari", "object_fg_ari", "miou", "robot_iou")
"""Per-frame figures of the K recorded slots' masks (see `analysis.metrics.segmentation`)."""
MERGED_SEG_KEYS: tuple[str, ...] = tuple(f"merged_{k}" for k in SLOT_SEG_KEYS)
"""The same figures for the slots merged to `EvalOptions.merge_to` as the policy merges them
(`analysis.slot_merge.merge_slot_set`): the masks its "where" grids are made of."""
SEG_KEYS: tuple[str, ...] = SLOT_SEG_KEYS + MERGED_SEG_KEYS
"""Per-frame segmentation figures kept as series."""
MERGE_KEYS: tuple[str, ...] = ("merge_changes", "merge_partitions")
"""The merge's stability over an episode's slot frames (see `segmentation_section`)."""
COUNT_KEYS: tuple[str, ...] = ("n_objects", "split", "merged")
LATENT_POINTS_PER_EPISODE = 20
SLOT_FRAMES_PER_EPISODE = 5


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """What to compute for each episode.

    Attributes:
        perception: Compute segmentation, affordance and latent metrics when recorded.
        latent_camera: Camera whose frame is a latent's reconstruction target when the
            latent does not record it (schema 1 files); None infers it (`Episode.latent`),
            else picks "top" if present, else the first camera.
        worst_frames: How many lowest-scoring frames per episode to keep for thumbnails.
        group_kinds: Object kinds whose instances are scored as one object (default: the
            pour task's 12 spheres form one object; `analysis.metrics.grouping`).
        merge_to: N of the `merged_*` figures: the K slots merged to min(N, K) as the
            `slots` representation merges them (the policy's default, 4).
        merge: The merge of the `merged_*` figures (`analysis.slot_merge_options.MERGES`:
            "vector", the policy's, or "occupied", the `slots_occupied` row's).
    """

    perception: bool = True
    latent_camera: str | None = None
    worst_frames: int = 3
    group_kinds: tuple[str, ...] = GROUPED_KINDS
    merge_to: int = 4
    merge: str = "vector"

    def __post_init__(self) -> None:
        if self.merge_to < 1:
            raise ValueError(f"merge_to must be >= 1, got {self.merge_to}")
        if self.merge not in MERGES:
            raise ValueError(f"merge must be one of {', '.join(MERGES)}, got {self.merge!r}")


def evaluate_episode(path: str | Path, options: EvalOptions | None = None) -> dict[str, Any]:
    """Computes one episode's metrics; never raises for bad data.

    Args:
        path: A finished episode file.
        options: What to compute (defaults: everything recorded).

    Returns:
        A JSON-ready dict with `path`, `status` ("ok" or "damaged"), and for "ok" the
        sections `episode`, `perception` (topics present), `segmentation`, `affordance`
        and `latents` (None where not recorded); for "damaged" an `error` line.
    """
    options = options or EvalOptions()
    try:
        with open_episode(path) as ep:
            if not ep.complete:
                return {"path": str(path), "status": "incomplete", "error": "never finished"}
            return _evaluate(ep, options)
    except (RecorderError, AnalysisError, OSError) as err:
        return {"path": str(path), "status": "damaged", "error": str(err)}


def segmentation_section(
    ep: Episode, options: EvalOptions | None = None
) -> dict[str, Any] | None:
    """The `segmentation` section of `evaluate_episode`, for an episode already open.

    The viewer's charts and episode table read this, so they show the report's figures.

    Returns:
        None without slot masks; else the means of `SEG_KEYS` (e.g. `object_fg_ari`, the
        report's headline, and `merged_object_fg_ari`, the same for the slots merged to
        `merge_to`) and their `series`: per scored frame, `t` (simulation time, seconds)
        and every key of `SEG_KEYS` and `COUNT_KEYS`. The merge's stability counts every
        slot frame, scored or not, camera by camera: `merge_changes` is the fraction of
        consecutive frames whose merged partition of the K slots differs (partitions are
        compared, not label names), of `merge_transitions` pairs (`merge_changed` of them);
        `merge_partitions` the number of distinct partitions.
    """
    if not _has_slots(ep):
        return None
    return _segmentation(ep, options or EvalOptions())[0]


def _has_slots(ep: Episode) -> bool:
    topics = ep.topics()
    return topics.get(schema.SLOTS_TOPIC, None) is not None and topics[schema.SLOTS_TOPIC].count > 0


def _evaluate(ep: Episode, options: EvalOptions) -> dict[str, Any]:
    topics = ep.topics()
    has_slots = _has_slots(ep)
    has_aff = schema.AFFORDANCES_TOPIC in topics and topics[schema.AFFORDANCES_TOPIC].count > 0
    latents = ep.latent_names()
    result: dict[str, Any] = {
        "path": str(ep.path),
        "status": "ok",
        "episode": episode_metrics(ep),
        "perception": {"slots": has_slots, "affordances": has_aff, "latents": latents},
        "segmentation": None,
        "affordance": None,
        "latents": None,
    }
    if not options.perception:
        return result
    matches: dict[int, dict[int, int]] = {}
    if has_slots:
        result["segmentation"], matches, result["slot_points"] = _segmentation(ep, options)
    if has_aff:
        result["affordance"] = _affordance_rows(ep, matches, has_slots)
    if latents:
        result["latents"] = {n: _latent(ep, n, options) for n in latents}
    return result


def episode_metrics(ep: Episode) -> dict[str, Any]:
    """Success, reward, length, first-progress time and action smoothness of one episode."""
    if ep.summary is None:
        raise AnalysisError(f"{ep.path}: episode never finished")
    steps = list(ep.steps())
    times = np.array([s.sim_time_ns for s in steps], np.int64)
    out: dict[str, Any] = {
        "task": ep.info.task,
        "seed": ep.info.seed,
        "policy": ep.info.policy,
        "encoder": ep.info.encoder or "",
        "episode_index": ep.info.episode_index,
        "success": bool(ep.summary.success),
        "reward": float(ep.summary.reward),
        "length": int(ep.summary.length),
        "duration_s": ep.duration_ns / 1e9,
        **object_counts(o.kind for o in ep.info.objects),
    }
    if ep.info.task in FIRST_EVENT_PREFIXES:
        name, prefix = FIRST_EVENT_PREFIXES[ep.info.task]
        out[name] = first_event_time(times, [s.events for s in steps], prefix)
    actions = np.array([s.action[:7] for s in steps[1:]], np.float64).reshape(-1, 7)
    out.update(action_smoothness(actions, 1.0 / ep.info.control_hz))
    for key, value in sorted(ep.summary.extra.items()):
        out[f"extra/{key}"] = float(value)
    return out


def _true_ids(ep: Episode, camera: str, t: int, tolerance_ns: int) -> np.ndarray | None:
    """True segmentation of `camera` nearest time `t`, or None if none is close enough."""
    idx_times = ep.step_times()
    if len(idx_times) == 0:
        return None
    nearest = int(idx_times[np.argmin(np.abs(idx_times - t))])
    if abs(nearest - t) > tolerance_ns:
        return None
    return ep.segmentation(camera, time_ns=t)


def _segmentation(
    ep: Episode, options: EvalOptions
) -> tuple[dict[str, Any], dict[int, dict[int, int]], list[list[float]]]:
    tolerance = int(0.5e9 / ep.info.control_hz)
    series: dict[str, list[float]] = {k: [] for k in ("t", *SEG_KEYS, *COUNT_KEYS)}
    matches: dict[int, dict[int, int]] = {}
    cameras: set[str] = set()
    skipped = 0
    slot_points: list[list[float]] = []
    table = grouping_table(
        [(o.instance_id, o.kind) for o in ep.info.objects], kinds=options.group_kinds
    )
    n_sets = max(ep.topics()[schema.SLOTS_TOPIC].count, 1)
    keep_every = max(1, n_sets // SLOT_FRAMES_PER_EPISODE)
    assignments: dict[str, list[np.ndarray]] = {}
    for k, (t, slot_set) in enumerate(ep.iter_slots()):
        if k % keep_every == 0 and slot_set.slots.ndim == 2:
            slot_points.extend(np.asarray(slot_set.slots, np.float64).tolist())
        merged_masks = _policy_merge(slot_set, options.merge_to, options.merge)
        if merged_masks is not None and len(slot_set.slots):
            assignments.setdefault(slot_set.camera, []).append(merged_masks[0])
        try:
            seg = _true_ids(ep, slot_set.camera, t, tolerance)
        except AnalysisError:
            seg = None
        if seg is None:
            skipped += 1
            continue
        cameras.add(slot_set.camera)
        ids = group_ids(seg, table)
        scores = segmentation_scores(ids, slot_set.masks)
        merged_scores = segmentation_scores(ids, merged_masks[1]) if merged_masks else {}
        series["t"].append(t / 1e9)
        for key in (*SLOT_SEG_KEYS, *COUNT_KEYS):
            series[key].append(float(scores[key]))
        for key in SLOT_SEG_KEYS:
            series[f"merged_{key}"].append(float(merged_scores.get(key, np.nan)))
        matches[t] = {slot: oid for oid, slot, _ in scores["matches"]}
    summary: dict[str, Any] = {
        "frames": len(series["t"]),
        "frames_without_truth": skipped,
        "grouped_kinds": list(options.group_kinds),
        "merge_to": options.merge_to,
    }
    stability = merge_stability(assignments.values())
    summary["merge_changes"] = stability.change_fraction
    summary["merge_changed"] = stability.changes
    summary["merge_transitions"] = stability.transitions
    summary["merge_partitions"] = stability.partitions
    for key in SEG_KEYS:
        x = np.asarray(series[key], np.float64)
        ok = x[np.isfinite(x)]
        summary[key] = float(ok.mean()) if ok.size else float("nan")
        summary[f"{key}_undefined_frames"] = int(x.size - ok.size)
    for key in ("split", "merged"):
        summary[f"{key}_mean"] = float(np.mean(series[key])) if series[key] else float("nan")
    order = np.argsort(np.nan_to_num(np.asarray(series["object_fg_ari"]), nan=np.inf))
    summary["worst"] = [
        {"t": series["t"][i], "object_fg_ari": series["object_fg_ari"][i]}
        for i in order[: options.worst_frames]
        if np.isfinite(series["object_fg_ari"][i])
    ]
    summary["cameras"] = sorted(cameras)
    summary["series"] = series
    return summary, matches, slot_points


def _policy_merge(slot_set: SlotSet, merge_to: int, merge: str = "vector") -> tuple[np.ndarray, np.ndarray] | None:
    """(assignment (K,), merged masks (M, H, W)) of the policy's merge; for no slots, the
    slots as they are; None where the merge is undefined (e.g. zero vectors: no cosine),
    which leaves the frame's merged figures NaN and out of the stability counts."""
    if slot_set.slots.ndim != 2 or not len(slot_set.slots):
        return np.zeros(0, np.int64), slot_set.masks
    try:
        merged = merge_named(slot_set, merge_to, merge)
    except ValueError:
        return None
    return merged.assignment, merged.masks


def _affordance_rows(
    ep: Episode, matches: dict[int, dict[int, int]], has_slots: bool
) -> dict[str, Any]:
    """Targets and probabilities of every slot matched to an object (rows for the scores)."""
    targets = {o.instance_id: list(o.affordances) for o in ep.info.objects}
    y_true: list[list[int]] = []
    y_prob: list[list[float]] = []
    times: list[float] = []
    unmatched = 0
    for t, pred in ep.iter_affordances():
        recorded = getattr(pred, "instance_ids", None)
        frame_matches = (
            dict(zip(pred.slot_ids.tolist(), np.asarray(recorded).tolist(), strict=True))
            if recorded is not None
            else matches.get(t, {})
        )
        for row, slot in enumerate(np.asarray(pred.slot_ids).tolist()):
            oid = frame_matches.get(int(slot))
            if oid is None or oid < OBJECT_MIN_ID or oid not in targets:
                unmatched += 1
                continue
            y_true.append(targets[oid])
            y_prob.append(np.asarray(pred.probabilities[row], np.float64).tolist())
            times.append(t / 1e9)
    note = None if has_slots else "no slot masks recorded: slots cannot be matched to objects"
    return {
        "labels": list(AFFORDANCES),
        "y_true": y_true,
        "y_prob": y_prob,
        "t": times,
        "unmatched_slots": unmatched,
        "note": note,
    }


def affordance_scores(
    rows: dict[str, Any], *, thresholds: np.ndarray | None = None
) -> dict[str, Any]:
    """Scores the matched rows of `evaluate_episode`'s `affordance` section(s)."""
    y_true = np.asarray(rows["y_true"], np.float64).reshape(-1, len(AFFORDANCES))
    y_prob = np.asarray(rows["y_prob"], np.float64).reshape(-1, len(AFFORDANCES))
    return aff_metrics.multilabel_scores(y_true, y_prob, thresholds=thresholds)


def _latent_camera(ep: Episode, latent: Latent | None, options: EvalOptions) -> tuple[str, str]:
    """(camera a latent is scored against, where that came from).

    The latent's own record says (schema 2: "recorded"); else `options.latent_camera`
    ("option"); else what replay inferred for a schema 1 file ("inferred"); else "top" if
    present, or the first camera ("guessed").
    """
    if latent is not None and latent.camera and ep.schema_version >= 2:
        return latent.camera, "recorded"
    if options.latent_camera is not None:
        return options.latent_camera, "option"
    if latent is not None and latent.camera:
        return latent.camera, "inferred"
    names = [c.name for c in ep.info.cameras]
    return ("top" if "top" in names else names[0]), "guessed"


def _latent(ep: Episode, name: str, options: EvalOptions) -> dict[str, Any]:
    camera, camera_from = _latent_camera(ep, ep.latent(name, step=0), options)
    means: list[np.ndarray] = []
    logvars: list[np.ndarray] = []
    bces: list[float] = []
    pixels = 0
    bce_skipped = 0
    sources: set[tuple[Any, ...]] = set()
    for t, lat in ep.iter_latents(name):
        means.append(np.asarray(lat.mean, np.float64).ravel())
        logvars.append(np.asarray(lat.logvar, np.float64).ravel())
        if lat.source is not None:
            sources.add(dataclasses.astuple(lat.source))
        if lat.reconstruction is None:
            continue
        target = _reconstruction_target(ep, camera, t, np.asarray(lat.reconstruction), lat.source)
        if target is None:
            bce_skipped += 1
            continue
        recon = np.asarray(lat.reconstruction, np.float64)
        if np.asarray(lat.reconstruction).dtype == np.uint8:
            recon = recon / 255.0
        bces.append(bce_sum(target, recon.reshape(target.shape)))
        pixels = target.size
    dims = {m.size for m in means}
    if len(dims) > 1:
        raise AnalysisError(
            f"{ep.path}: latent {name!r} changes size within the episode: {sorted(dims)}"
        )
    dim = dims.pop() if dims else 0
    stats = latent_statistics(
        np.asarray(means).reshape(-1, dim), np.asarray(logvars).reshape(-1, dim)
    )
    bce = np.asarray(bces, np.float64)
    finite_rows = [
        m
        for m, lv in zip(means, logvars, strict=True)
        if np.all(np.isfinite(m)) and np.all(np.isfinite(lv))
    ]
    step = max(1, len(finite_rows) // LATENT_POINTS_PER_EPISODE)
    stats.update(
        {
            "camera": camera,
            "camera_from": camera_from,
            "sources": [dict(zip(_SOURCE_FIELDS, src, strict=True)) for src in sorted(sources)],
            "bce": float(bce.mean()) if bce.size else float("nan"),
            "bce_per_pixel": float(bce.mean() / pixels) if bce.size and pixels else float("nan"),
            "bce_frames": int(bce.size),
            "bce_skipped": bce_skipped,
            "points": [r.tolist() for r in finite_rows[::step]],
        }
    )
    return stats


_SOURCE_FIELDS = tuple(f.name for f in dataclasses.fields(ModelSource))


def _reconstruction_target(
    ep: Episode, camera: str, t: int, recon: np.ndarray, source: ModelSource | None
) -> np.ndarray | None:
    """The image a reconstruction is scored against: what the model saw, or None.

    With a recorded source, the model's input is rebuilt from the camera's frame as the
    encoder made it: "rgb" = RGB / 255 resized (bilinear, antialiased) to the input size,
    "object_mask" = (true id >= 3) after a nearest-neighbour resize. Without one (schema 1),
    (H, W) or (H, W, 1) reconstructions are scored against the object mask and (H, W, 3)
    ones against the RGB frame, both at the camera's own size.
    """
    shape = recon.shape
    kind = source.input if source is not None else ("rgb" if len(shape) == 3 and shape[2] == 3 else "object_mask")
    size = (source.input_width, source.input_height) if source is not None else None
    try:  # decode only the image the target is made of
        seg = ep.segmentation(camera, time_ns=t) if kind != "rgb" else None
        rgb = ep.frame(camera, time_ns=t).rgb if kind == "rgb" else None
    except AnalysisError:
        return None
    if rgb is not None:
        if size is not None and (rgb.shape[1], rgb.shape[0]) != size:
            rgb = np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BILINEAR))
        return rgb.astype(np.float64) / 255.0 if rgb.shape == shape else None
    if seg is None:
        return None
    if size is not None and (seg.shape[1], seg.shape[0]) != size:
        seg = np.asarray(Image.fromarray(seg.astype(np.int32)).resize(size, Image.Resampling.NEAREST))
    mask = (seg >= OBJECT_MIN_ID).astype(np.float64)
    if mask.size != recon.size or mask.shape != shape[:2]:
        return None
    return mask.reshape(shape)
