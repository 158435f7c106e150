"""Synthetic, deterministic episode records for tests and benchmarks (no simulator needed).

The records obey the format's conventions (unit quaternions, OpenCV cameras, ids from
`FIRST_OBJECT_ID`) but show nothing physical.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from recorder.records import (
    FIRST_OBJECT_ID,
    BodyPoses,
    CameraFrame,
    CameraInfo,
    EpisodeInfo,
    EpisodeSummary,
    ObjectInfo,
    SceneBundle,
    Step,
)

TINY_MJCF = """<mujoco model="tiny">
  <asset><mesh name="cup" file="cup.stl"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="link0" pos="0 0 0.1"><geom type="box" size="0.05 0.05 0.05"/></body>
    <body name="target_cup" pos="0.3 0 0.05"><freejoint/><geom type="mesh" mesh="cup"/></body>
  </worldbody>
</mujoco>
"""
"""A tiny MJCF with one mesh asset and two bodies."""

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
CONTROL_HZ = 20.0


def make_info(
    *,
    size: int = 32,
    cameras: tuple[str, ...] = ("front",),
    seed: int = 0,
    episode_index: int = 0,
    task: str = "pour",
) -> EpisodeInfo:
    """Returns EpisodeInfo for a synthetic episode with `size` x `size` cameras."""
    cams = tuple(
        CameraInfo(
            name=name,
            width=size,
            height=size,
            fx=size * 1.2,
            fy=size * 1.2,
            cx=size / 2,
            cy=size / 2,
            position=(1.0 + i, 0.0, 0.8),
            wxyz=(0.5, -0.5, 0.5, -0.5),
        )
        for i, name in enumerate(cameras)
    )
    objects = (
        ObjectInfo(
            instance_id=FIRST_OBJECT_ID,
            name="target_cup",
            kind="cup",
            kind_id=4,
            affordances=(0, 0, 0, 1, 0),
            rgba=(0.8, 0.2, 0.2, 1.0),
        ),
    )
    return EpisodeInfo(
        task=task,
        seed=seed,
        policy="expert",
        episode_index=episode_index,
        control_hz=CONTROL_HZ,
        config={"task": task, "resolution": size},
        objects=objects,
        cameras=cams,
        joint_names=JOINT_NAMES,
    )


def make_scene() -> SceneBundle:
    """Returns the tiny scene: MJCF, one fake STL asset, two recorded bodies."""
    return SceneBundle(
        mjcf_xml=TINY_MJCF,
        assets={"cup.stl": b"solid cup\nendsolid cup\n"},
        body_names=("link0", "target_cup"),
    )


def make_records(
    info: EpisodeInfo,
    scene: SceneBundle,
    num_steps: int,
    *,
    seed: int = 0,
    depth: bool = True,
    segmentation: bool = True,
) -> Iterator[tuple[Step, BodyPoses, tuple[CameraFrame, ...]]]:
    """Yields `num_steps` deterministic (step, poses, frames) triples.

    Images are smooth gradients with a moving square (compress like renders, not noise).
    """
    rng = np.random.default_rng(seed)
    n = len(scene.body_names)
    period_ns = int(round(1e9 / info.control_hz))
    for i in range(num_steps):
        step = Step(
            index=i,
            sim_time_ns=i * period_ns,
            joint_pos=rng.normal(size=7),
            joint_vel=rng.normal(size=7),
            gripper=0.04,
            action=rng.normal(size=8),
            action_chunk=rng.normal(size=(10, 7)),
            reward=float(i % 100),
            reward_terms={"in_cup": float(i % 7), "spill": -0.5},
            events=("sphere_in_cup:sphere_03",) if i % 50 == 49 else (),
        )
        quat = rng.normal(size=(n, 4))
        poses = BodyPoses(
            position=rng.normal(size=(n, 3)),
            wxyz=quat / np.linalg.norm(quat, axis=1, keepdims=True),
        )
        frames = tuple(
            _frame(cam, i, depth=depth, segmentation=segmentation) for cam in info.cameras
        )
        yield step, poses, frames


def _frame(cam: CameraInfo, i: int, *, depth: bool, segmentation: bool) -> CameraFrame:
    h, w = cam.height, cam.width
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack(
        [(xx * 255 // max(w - 1, 1)), (yy * 255 // max(h - 1, 1)), np.full_like(xx, (i * 5) % 256)],
        axis=-1,
    ).astype(np.uint8)
    seg = np.ones((h, w), np.uint16)
    x0 = (i * 3) % max(w - 8, 1)
    seg[h // 3 : h // 3 + 8, x0 : x0 + 8] = FIRST_OBJECT_ID
    rgb[seg == FIRST_OBJECT_ID] = (200, 40, 40)
    d = (1.0 + yy / h).astype(np.float32)
    return CameraFrame(
        camera=cam.name,
        rgb=rgb,
        depth=d if depth else None,
        segmentation=seg if segmentation else None,
    )


def summary_for(num_steps: int, *, success: bool = True) -> EpisodeSummary:
    """Returns a plausible EpisodeSummary for a synthetic episode."""
    return EpisodeSummary(
        success=success, reward=75.0, length=num_steps, terminated=success, extra={"spilled": 1.0}
    )


def write_episode(
    path: str | os.PathLike[str],
    num_steps: int,
    *,
    seed: int = 0,
    episode_index: int = 0,
    size: int = 32,
    cameras: tuple[str, ...] = ("front",),
    finish: bool = True,
    **writer_kw: object,
) -> EpisodeInfo:
    """Writes a whole synthetic episode with `EpisodeWriter` and returns its info."""
    from recorder.mcap_sink import EpisodeWriter

    info = make_info(size=size, cameras=cameras, seed=seed, episode_index=episode_index)
    scene = make_scene()
    with EpisodeWriter(path, info, scene, **writer_kw) as writer:  # type: ignore[arg-type]
        for step, poses, frames in make_records(info, scene, num_steps, seed=seed):
            writer.write_step(step, poses, frames)
        if finish:
            writer.finish(summary_for(num_steps))
    return info
