"""`rolldeck export-rrd`: replay recorded episodes into a native Rerun `.rrd` file.

Reads only through `analysis.replay` and writes only through `recorder.rerun_sink.RerunSink`
(columnar `send_columns`). RGB frames go as the recording holds them (`EncodedFrame`: the
JPEG/PNG bytes, never decoded); the meshes are the recording's `/scene` glTF, or its MJCF
compiled when it has none (`viewer.meshes`). A run folder's episodes become one recording
each, merged into one file by the `rerun` CLI that ships with rerun-sdk. Nothing here
imports the sim, torch or (for an episode with `/scene`) mujoco.

The output is replaced whole: an episode goes to a temporary file beside it (the sink's
`write_atomic`), a run's parts and their merge to a temporary folder beside it,
`.rolldeck-rrd-<pid>-*`, renamed into place when complete and removed on every way out.
A kill leaves the previous file as it was; the temporary names carry the pid, so the next
export removes those of processes that are gone.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.abc
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from analysis.replay import Episode, open_episode, open_run
from recorder import schema
from recorder.safe_files import sweep_stale
from viewer.errors import ExportError
from viewer.meshes import extract_meshes, recorded_meshes

TEMP_PREFIX = ".rolldeck-rrd-"
_STALE_FOLDER = re.compile(r"^\.rolldeck-rrd-(?P<pid>\d+)-")


@dataclasses.dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    Attributes:
        episodes: Number of episodes exported.
        steps: Total number of steps.
    """

    episodes: int
    steps: int


class _NoPandas(importlib.abc.MetaPathFinder):
    """A finder refusing `pandas` (see `pyarrow_without_pandas`)."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name == "pandas" or name.startswith("pandas."):
            raise ModuleNotFoundError(f"{name} is not loaded during a Rerun export", name=name)


@contextlib.contextmanager
def pyarrow_without_pandas() -> Iterator[None]:
    """For a process that only exports: refuses the import of pandas while it runs.

    rerun hands Python lists (entity paths, class names, media types) to `pyarrow.array`,
    whose first such call imports pandas (~0.5 s on a loaded 2-core machine) only to ask
    whether the list is a pandas object; nothing an export logs is. pyarrow then takes
    pandas as absent for that question alone (`to_pandas` and the like import it again
    when asked), so this is for whole export processes (`rolldeck export-rrd`, the Rerun
    importer), not for library callers. A no-op when pandas is already loaded.
    """
    if "pandas" in sys.modules:
        yield
        return
    finder = _NoPandas()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)


def export_episode(ep: Episode, output: str | os.PathLike[str]) -> int:
    """Writes one episode to `output` (.rrd) and returns its number of steps."""
    rid = f"{ep.path.parent.name}/{ep.path.name.split('.')[0]}"
    return log_episode(ep, mode="save", path=output, recording_id=rid)


def log_episode(ep: Episode, **sink_options: Any) -> int:
    """Logs one episode through a `RerunSink` made with `sink_options`; returns its steps.

    Raises:
        ExportError: A camera has fewer frames than the episode has steps.
        SceneBuildError: The recorded MJCF does not compile.
    """
    from recorder.rerun_sink import RerunSink

    cams = [c.name for c in ep.info.cameras]
    topics = ep.topics()
    framed = ep.frame_steps()  # every step, unless recorded with `frame_every`
    for cam in cams:
        info = topics.get(schema.camera_topic(cam, schema.RGB))
        frames = 0 if info is None else info.count
        if frames != len(framed):
            raise ExportError(f"{ep.path}: camera {cam!r} has {frames} frames for {ep.num_steps} steps "
                              "(an unfinished or inconsistent recording); nothing exported")  # fmt: skip
    parts = recorded_meshes(ep)
    if parts is None:  # recorded before `/scene`: compile its MJCF
        parts = extract_meshes(ep.scene).parts
    n = 0
    with RerunSink(ep.info, ep.scene, meshes=parts, flush_every=250, **sink_options) as sink:
        frame_iters = [_encoded_frames(ep, c, framed) for c in cams]
        has_frames = set(framed.tolist())
        for i, step in enumerate(ep.steps()):
            frames = tuple(next(it) for it in frame_iters) if i in has_frames else ()
            sink.write_step(step, ep.poses(i), frames)
            n += 1
        for t, slots in ep.iter_slots():
            sink.write_slots(t, slots)
        for t, aff in ep.iter_affordances():
            sink.write_affordances(t, aff)
        for name in ep.latent_names():
            for t, lat in ep.iter_latents(name):
                sink.write_latent(t, lat)
        if ep.summary is not None:
            sink.finish(ep.summary)
    return n


def _aligned(ep: Episode, topic: str, times: np.ndarray) -> Iterator[np.ndarray | None]:
    """The images of `topic` at each of `times` (None where it has none), in one pass."""
    records = ep.records(topic) if topic in ep.topics() else iter(())
    t, image = next(records, (None, None))
    for want in times:
        while t is not None and t < want:
            t, image = next(records, (None, None))
        yield image if t == want else None


def _encoded_frames(ep: Episode, camera: str, framed: np.ndarray) -> Iterator[Any]:
    """Yields each frame of a camera as an `EncodedFrame`: the recorded RGB bytes as they
    are, with the depth and segmentation recorded at the same time."""
    from recorder.rerun_sink import EncodedFrame

    times = ep.message_times(schema.camera_topic(camera, schema.RGB))
    depths = _aligned(ep, schema.camera_topic(camera, schema.DEPTH), times)
    segs = _aligned(ep, schema.camera_topic(camera, schema.SEGMENTATION), times)
    for k, (depth, seg) in zip(framed, zip(depths, segs, strict=True), strict=True):
        fmt, data = ep.encoded_rgb(camera, step=int(k))
        yield EncodedFrame(camera, fmt, data, depth, seg)


def _rerun_cli() -> str:
    found = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(found).exists():
        raise ExportError("the `rerun` command of rerun-sdk is not on PATH (needed to merge)")
    return found


def export_rrd(
    path: str | os.PathLike[str], output: str | os.PathLike[str], *, episode: str | None = None
) -> ExportResult:
    """Exports an episode file, or every episode (or `episode`) of a run folder, to one .rrd.

    The previous `output` stays as it was until the new one is complete (see the module).

    Raises:
        ExportError: The output cannot be written, or `episode` is not in the run.
        OSError: The output's folder is read-only or full (`filename` names the file).
        PathNotFoundError, NotARunError, NotAnEpisodeError, CorruptEpisodeError: Bad input.
    """
    path, output = Path(path), Path(output)
    if output.suffix != ".rrd":
        raise ExportError(f"{output}: the output must end in .rrd")
    if not output.parent.is_dir():
        raise ExportError(f"{output.parent}: no such folder for the output")
    if path.is_dir():
        run = open_run(path)
        paths = run.episode_paths
        if episode is not None:
            paths = [p for p in paths if episode in (p.name, p.name.split(".")[0])]
            if not paths and episode.isdigit():
                paths = [
                    p for p in run.episode_paths if p.name == f"episode_{int(episode):04d}.mcap"
                ]
            if not paths:
                raise ExportError(f"{path}: no finished episode {episode!r}")
        if not paths:
            raise ExportError(f"{path}: the run has no finished episode to export")
    else:
        paths = [path]
    sweep_stale(output.parent, _STALE_FOLDER)  # what killed exports left
    sweep_stale(output.parent, re.compile(rf"^\.{re.escape(output.name)}\.(?P<pid>\d+)\.tmp$"))
    if len(paths) == 1:
        with open_episode(paths[0]) as ep:
            return ExportResult(1, export_episode(ep, output))
    steps = 0
    with tempfile.TemporaryDirectory(prefix=f"{TEMP_PREFIX}{os.getpid()}-", dir=output.parent) as tmp:
        parts = []
        for p in paths:
            part = Path(tmp) / (p.name.split(".")[0] + ".rrd")
            with open_episode(p) as ep:
                steps += export_episode(ep, part)
            parts.append(str(part))
        merged = Path(tmp) / "merged.rrd"
        proc = subprocess.run(
            [_rerun_cli(), "rrd", "merge", *parts, "-o", str(merged)],
            capture_output=True,
            text=True,
            env={**os.environ, "RERUN_ANALYTICS": "off"},
            check=False,
        )
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["unknown error"])[-1]
            raise ExportError(f"{output}: rerun rrd merge failed ({last}); nothing was replaced")
        os.replace(merged, output)
    return ExportResult(len(paths), steps)
