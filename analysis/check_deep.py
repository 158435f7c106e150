"""`rolldeck check --deep`: every message decoded, and the manifest against the files.

CRCs prove the bytes are the ones written; they cannot tell that what was written makes
sense. `check_payloads` decodes every message of every topic against its schema (every
image included) and checks what it holds against the episode's own facts: image sizes
against the camera calibrations, one slot mask per slot at the camera's resolution, five
affordance probabilities in [0, 1] per slot, finite numbers. `check_manifest` checks
what `run.json` says of each episode (index, seed, outcome, config) against the episode's
metadata; it is cheap and runs in every `check`.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np

from analysis.replay import Episode, Run, open_episode
from recorder import schema
from recorder.errors import RecorderError
from recorder.records import (
    AFFORDANCES,
    AffordancePrediction,
    BodyPoses,
    CameraFrame,
    Latent,
    SlotSet,
    Step,
)
from recorder.topics import kind_of


def _image_problem(what: str, image: np.ndarray | None, hw: tuple[int, int], channels: int | None) -> str | None:
    if image is None:
        return None
    want = (*hw, channels) if channels else hw
    if image.shape != want:
        return f"{what} is {'x'.join(map(str, image.shape))}, its calibration says {'x'.join(map(str, want))}"
    return None


def _frame_problems(camera: str, frame: CameraFrame, hw: tuple[int, int]) -> list[str]:
    found = [_image_problem(f"{camera} rgb", frame.rgb, hw, 3),
             _image_problem(f"{camera} depth", frame.depth, hw, None),
             _image_problem(f"{camera} segmentation", frame.segmentation, hw, None)]  # fmt: skip
    if frame.depth is not None and not np.all(np.isfinite(frame.depth)):
        found.append(f"{camera} depth has non-finite values")
    return [p for p in found if p]


def _record_problems(record: Any, ep: Episode, sizes: dict[str, tuple[int, int]]) -> list[str]:
    if isinstance(record, Step):
        n = len(ep.info.joint_names)
        if record.joint_pos.shape != (n,) or record.joint_vel.shape != (n,):
            return [f"step {record.index}: {record.joint_pos.shape[0]} joint positions for {n} joints"]
        values = [record.joint_pos, record.joint_vel, record.action, [record.reward]]
        if not all(np.all(np.isfinite(np.asarray(v, np.float64))) for v in values):
            return [f"step {record.index}: non-finite joint state, action or reward"]
    elif isinstance(record, BodyPoses):
        if len(record.position) < len(ep.body_names) or record.position.shape[0] != record.wxyz.shape[0]:
            return [f"{len(record.position)} poses for {len(ep.body_names)} bodies"]
        if not (np.all(np.isfinite(record.position)) and np.all(np.isfinite(record.wxyz))):
            return ["non-finite poses"]
    elif isinstance(record, SlotSet):
        k = record.slots.shape[0]
        hw = sizes.get(record.camera)
        if hw is None:
            return [f"slots of unknown camera {record.camera!r}"]
        if record.masks.shape != (k, *hw) and record.masks.shape != (k, 0, 0):  # (K, 0, 0): shared
            return [f"slot masks are {record.masks.shape}, want ({k}, {hw[0]}, {hw[1]}) for {k} slots"]
    elif isinstance(record, AffordancePrediction):
        p = np.asarray(record.probabilities, np.float64)
        if p.ndim != 2 or p.shape[1] != len(AFFORDANCES) or p.shape[0] != len(record.slot_ids):
            return [f"affordances are {p.shape}, want ({len(record.slot_ids)}, {len(AFFORDANCES)})"]
        if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > 1):
            return ["affordance probabilities outside [0, 1]"]
    elif isinstance(record, Latent):
        if record.mean.shape != record.logvar.shape or not np.all(np.isfinite(record.mean)):
            return [f"latent {record.name}: mean {record.mean.shape} and logvar {record.logvar.shape}, or non-finite"]
    return []


def check_payloads(ep: Episode) -> list[str]:
    """Decodes every message of every topic of an open episode; returns problems (one per
    topic at most: the first message that is wrong)."""
    problems: list[str] = []
    sizes: dict[str, tuple[int, int]] = {}
    for camera in ep.info.cameras:
        try:
            calibration = ep.calibration(camera.name)
        except RecorderError as err:
            problems.append(str(err).removeprefix(f"{ep.path} "))
            continue
        sizes[camera.name] = (int(calibration.height), int(calibration.width))
        if (camera.width, camera.height) != (calibration.width, calibration.height):
            problems.append(f"{camera.name}: metadata says {camera.width}x{camera.height}, calibration "
                            f"{calibration.width}x{calibration.height}")  # fmt: skip
        try:
            for _, frame in ep.iter_frames(camera.name):
                found = _frame_problems(camera.name, frame, sizes[camera.name])
                if found:
                    problems += found
                    break
        except RecorderError as err:
            problems.append(str(err).removeprefix(f"{ep.path} "))
    camera_streams = {schema.camera_topic(c.name, s) for c in ep.info.cameras
                      for s in (schema.RGB, schema.DEPTH, schema.SEGMENTATION)}  # fmt: skip
    for topic in sorted(ep.topics()):
        if topic in camera_streams:
            continue  # decoded above, as frames
        if kind_of(topic) is None:
            problems.append(f"{topic}: not a rolldeck topic")
            continue
        try:
            for _, record in ep.records(topic):
                found = _record_problems(record, ep, sizes)
                if found:
                    problems += [f"{topic}: {p}" for p in found]
                    break
        except RecorderError as err:
            problems.append(str(err).removeprefix(f"{ep.path} "))
    return problems


def check_manifest(run: Run, *, skip: Collection[str] = ()) -> list[str]:
    """What `run.json` says against the files: listed files present and unlisted ones
    absent, and for each listed episode its index, seed, outcome and task config.

    Args:
        run: The run.
        skip: Names of episode files already found damaged (and verified by `check_episode`
            otherwise): their content is not compared, and the others are read unverified.
    """
    if run.manifest is None:
        return []
    entries = {str(e["file"]): e for e in run.manifest["episodes"]}
    present = {p.name: p for p in run.episode_paths}
    problems = [f"run.json lists {name}, which is missing" for name in sorted(set(entries) - set(present))]
    problems += [f"{name} is finished but not in run.json" for name in sorted(set(present) - set(entries))]
    config = run.manifest.get("config")
    task_config = config.get("task_config") if isinstance(config, dict) else None
    for name in sorted(set(entries) & set(present) - set(skip)):
        entry = entries[name]
        try:
            with open_episode(present[name], verify="none") as ep:
                said = {"index": ep.info.episode_index, "seed": ep.info.seed}
                if ep.summary is not None:
                    said |= {"success": ep.summary.success, "length": ep.summary.length,
                             "reward": ep.summary.reward}  # fmt: skip
                wrong = [f"{k} {entry.get(k)!r} (file: {v!r})" for k, v in said.items()
                         if k in entry and entry[k] != v and not _close(entry[k], v)]  # fmt: skip
                if isinstance(task_config, dict):
                    wrong += [f"task_config.{k} {v!r} (file: {ep.info.config.get(k)!r})"
                              for k, v in sorted(task_config.items())
                              if k in ep.info.config and ep.info.config.get(k) != v]  # fmt: skip
        except RecorderError:
            continue  # the episode's own check reports it
        if wrong:
            problems.append(f"run.json says of {name}: {'; '.join(wrong[:3])}")
    return problems


def _close(a: Any, b: Any) -> bool:
    try:
        return bool(np.isclose(float(a), float(b), rtol=1e-9, atol=1e-9))
    except (TypeError, ValueError):
        return False
