"""Typed replay of recorded episodes and runs: the one reading path of rolldeck.

Analysis, the viewer, export and tests read recordings only through `open_episode` and
`open_run`. Metadata and the summary are read from the MCAP summary section; a frame or
step is fetched through the MCAP indexes (one chunk read), never by scanning the file.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError

from analysis.errors import LookupFailedError, NotARunError, PathNotFoundError
from analysis.mcap_index import ChannelIndex, McapIndex
from recorder import convert, schema
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, RecorderError
from recorder.proto import rolldeck_pb2 as pb
from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    CameraFrame,
    EpisodeInfo,
    EpisodeSummary,
    Latent,
    SceneBundle,
    SlotSet,
    Step,
)
from recorder.run import MANIFEST_NAME, read_manifest

T = TypeVar("T")

_EXPECTED_SCHEMAS: dict[str, str] = {
    schema.STEP_TOPIC: "rolldeck.Step",
    schema.TF_TOPIC: "foxglove.FrameTransforms",
    schema.SLOTS_TOPIC: "rolldeck.SlotSet",
    schema.AFFORDANCES_TOPIC: "rolldeck.AffordancePrediction",
}
_STREAM_SCHEMAS = {
    schema.RGB: "foxglove.CompressedImage",
    schema.DEPTH: "foxglove.RawImage",
    schema.SEGMENTATION: "foxglove.RawImage",
    schema.CALIBRATION: "foxglove.CameraCalibration",
}


@dataclass(frozen=True)
class TopicInfo:
    """One topic of an episode.

    Attributes:
        schema: Schema name, e.g. "foxglove.CompressedImage".
        count: Number of messages.
    """

    schema: str
    count: int


def _parse(cls: Callable[[], Any], data: bytes, where: str) -> Any:
    msg = cls()
    try:
        msg.ParseFromString(data)
    except DecodeError as err:
        raise CorruptEpisodeError(
            f"{where}: undecodable {msg.DESCRIPTOR.full_name} message"
        ) from err
    return msg


class Episode:
    """One recorded episode. Open with `open_episode`; use as a context manager.

    Attributes:
        path: The file.
        info: Facts written at open (task, seed, objects, cameras, ...).
        summary: The outcome, or None if the episode never closed.
        complete: True if the episode was finished (summary written, file renamed).
    """

    def __init__(self, path: Path, index: McapIndex) -> None:
        self.path = path
        self._mcap = index
        meta = index.metadata.get(schema.EPISODE_METADATA)
        if meta is None:
            raise NotAnEpisodeError(
                f"{path}: an MCAP file but not a rolldeck episode "
                f"(no {schema.EPISODE_METADATA} metadata)"
            )
        self.info: EpisodeInfo = convert.info_from_metadata(meta, str(path))
        self._check_schemas()
        summary_meta = index.metadata.get(schema.SUMMARY_METADATA)
        self.summary: EpisodeSummary | None = (
            None if summary_meta is None else convert.summary_from_metadata(summary_meta, str(path))
        )
        self.complete = self.summary is not None and not path.name.endswith(schema.PARTIAL_SUFFIX)
        self._cameras = {c.name: c for c in self.info.cameras}

    def _check_schemas(self) -> None:
        for topic, (_, name) in self._mcap.channels.items():
            expected = _EXPECTED_SCHEMAS.get(topic)
            if topic.startswith("/camera/"):
                expected = _STREAM_SCHEMAS.get(topic.rsplit("/", 1)[-1])
            elif topic.startswith(schema.LATENT_TOPIC_PREFIX):
                expected = "rolldeck.Latent"
            if expected is not None and name != expected:
                raise NotAnEpisodeError(
                    f"{self.path}: topic {topic} has schema {name!r}, expected {expected!r}"
                )

    # ------------------------------------------------------------------ facts

    @property
    def schema_version(self) -> int:
        """The episode format version the file was written with (1 or 2)."""
        return int(self._mcap.metadata[schema.EPISODE_METADATA]["schema_version"])

    @property
    def provenance(self) -> dict[str, str] | None:
        """Versions of Python, the key packages and the code that wrote the file
        (`recorder.provenance`); None for files written before schema 2."""
        meta = self._mcap.metadata.get(schema.PROVENANCE_METADATA)
        return None if meta is None else dict(meta)

    @property
    def conventions(self) -> dict[str, str] | None:
        """The file's `rolldeck.conventions` metadata (None before schema 2)."""
        meta = self._mcap.metadata.get(schema.CONVENTIONS_METADATA)
        return None if meta is None else dict(meta)

    @property
    def recovered(self) -> bool:
        """True if the file had no summary section and was read from its complete chunks."""
        return self._mcap.recovered

    @property
    def size_bytes(self) -> int:
        """File size in bytes."""
        return self.path.stat().st_size

    @property
    def num_steps(self) -> int:
        """Number of recorded steps."""
        return self._mcap.message_counts.get(schema.STEP_TOPIC, 0)

    @property
    def duration_ns(self) -> int:
        """Simulated time from the first to the last recorded message, nanoseconds."""
        return self._mcap.end_time - self._mcap.start_time

    def topics(self) -> dict[str, TopicInfo]:
        """Every topic with its schema name and message count (read from the summary)."""
        return {
            t: TopicInfo(s, self._mcap.message_counts.get(t, 0))
            for t, (_, s) in sorted(self._mcap.channels.items())
        }

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        """The raw MCAP metadata records, name -> map."""
        return self._mcap.metadata

    @cached_property
    def scene(self) -> SceneBundle:
        """The embedded scene (MJCF, assets, recorded body names); read on first use."""
        meta = self._mcap.metadata.get(schema.SCENE_METADATA, {})
        attachments = {n: self._mcap.attachment(n) for n in self._mcap.attachment_names()}
        return convert.scene_from_mcap(meta, attachments, str(self.path))

    @cached_property
    def body_names(self) -> tuple[str, ...]:
        """Names of the bodies in `poses`, in order (read from metadata, no attachment)."""
        return convert.body_names_from_metadata(
            self._mcap.metadata.get(schema.SCENE_METADATA, {}), str(self.path)
        )

    def step_times(self) -> np.ndarray:
        """(num_steps,) int64 simulation time of every step, from the message index."""
        return self._mcap.channel_index(schema.STEP_TOPIC).times

    # ------------------------------------------------------------------ lookups

    def _k(self, idx: ChannelIndex, *, step: int | None, time_ns: int | None, latest: bool = False) -> int:
        """Position in `idx` of the message nearest the time of `step` or `time_ns` (with
        `latest`, the last one at or before it; -1 when there is none)."""
        if (step is None) == (time_ns is None):
            raise LookupFailedError("give exactly one of step= or time_ns=")
        if step is not None:
            times = self.step_times()
            if not 0 <= step < len(times):
                raise LookupFailedError(
                    f"{self.path}: step {step} out of range (0..{len(times) - 1})"
                )
            time_ns = int(times[step])
        if len(idx.times) == 0:
            raise LookupFailedError(f"{self.path}: no messages on {idx.topic}")
        if latest:
            return int(np.searchsorted(idx.times, time_ns, side="right")) - 1
        k = int(np.searchsorted(idx.times, time_ns))
        if k == len(idx.times) or (k > 0 and time_ns - idx.times[k - 1] <= idx.times[k] - time_ns):
            k -= 1
        return k

    def _decode(self, topic: str, k: int, cls: Callable[[], Any]) -> tuple[int, Any]:
        idx = self._mcap.channel_index(topic)
        t, data = self._mcap.message(idx, k)
        return t, _parse(cls, data, f"{self.path} {topic}")

    def _camera(self, camera: str) -> None:
        if camera not in self._cameras:
            raise LookupFailedError(
                f"{self.path}: no camera {camera!r}; cameras are {sorted(self._cameras)}"
            )

    def step(self, i: int) -> Step:
        """Returns the i-th recorded step (equal to `Step.index` in a contiguous episode)."""
        idx = self._mcap.channel_index(schema.STEP_TOPIC)
        return convert.step_from_proto(
            self._decode(schema.STEP_TOPIC, self._k(idx, step=i, time_ns=None), pb.Step)[1]
        )

    def steps(self) -> Iterator[Step]:
        """Yields every step in time order."""
        idx = self._mcap.channel_index(schema.STEP_TOPIC)
        where = f"{self.path} {schema.STEP_TOPIC}"
        for _, data in self._mcap.iter_messages(idx):
            yield convert.step_from_proto(_parse(pb.Step, data, where))

    def poses(self, step: int) -> BodyPoses:
        """Returns the world poses of `scene.body_names` at a step."""
        idx = self._mcap.channel_index(schema.TF_TOPIC)
        _, msg = self._decode(
            schema.TF_TOPIC, self._k(idx, step=step, time_ns=None), FrameTransforms
        )
        return convert.poses_from_proto(msg, len(self.body_names))

    def frame(
        self, camera: str, *, step: int | None = None, time_ns: int | None = None
    ) -> CameraFrame:
        """Returns the camera frame nearest a step's time or a simulation time.

        Args:
            camera: Camera name.
            step: Step position (0-based); exclusive with `time_ns`.
            time_ns: Simulation time, nanoseconds.

        Raises:
            LookupFailedError: Unknown camera, step out of range, or no frames.
        """
        self._camera(camera)
        rgb_topic = schema.camera_topic(camera, schema.RGB)
        k = self._k(self._mcap.channel_index(rgb_topic), step=step, time_ns=time_ns)
        return self._frame_at(camera, k)

    def _frame_at(self, camera: str, k: int) -> CameraFrame:
        t, rgb = self._decode(schema.camera_topic(camera, schema.RGB), k, CompressedImage)
        images: dict[str, np.ndarray | None] = {}
        for stream in (schema.DEPTH, schema.SEGMENTATION):
            topic = schema.camera_topic(camera, stream)
            idx = self._mcap.channel_index(topic)
            j = int(np.searchsorted(idx.times, t))
            images[stream] = None
            if j < len(idx.times) and idx.times[j] == t:
                images[stream] = convert.raw_image_from_proto(self._decode(topic, j, RawImage)[1])
        return CameraFrame(
            camera=camera,
            rgb=convert.rgb_from_proto(rgb),
            depth=images[schema.DEPTH],
            segmentation=images[schema.SEGMENTATION],
        )

    def iter_frames(self, camera: str) -> Iterator[tuple[int, CameraFrame]]:
        """Yields (sim_time_ns, frame) for every frame of a camera, in time order."""
        self._camera(camera)
        idx = self._mcap.channel_index(schema.camera_topic(camera, schema.RGB))
        for k in range(len(idx.times)):
            yield int(idx.times[k]), self._frame_at(camera, k)

    def calibration(self, camera: str) -> CameraCalibration:
        """Returns the first recorded `foxglove.CameraCalibration` of a camera."""
        self._camera(camera)
        return self._decode(schema.camera_topic(camera, schema.CALIBRATION), 0, CameraCalibration)[
            1
        ]

    # ------------------------------------------------------------------ perception

    def _at(
        self, topic: str, cls: Any, conv: Callable[[Any], T], step: int | None, time_ns: int | None,
        latest: bool = False,
    ) -> T | None:
        idx = self._mcap.channel_index(topic)
        if len(idx.times) == 0:
            return None
        k = self._k(idx, step=step, time_ns=time_ns, latest=latest)
        return None if k < 0 else conv(self._decode(topic, k, cls)[1])

    def _iter(self, topic: str, cls: Any, conv: Callable[[Any], T]) -> Iterator[tuple[int, T]]:
        idx = self._mcap.channel_index(topic)
        for t, data in self._mcap.iter_messages(idx):
            yield t, conv(_parse(cls, data, f"{self.path} {topic}"))

    def slots(self, *, step: int | None = None, time_ns: int | None = None,
              latest: bool = False) -> SlotSet | None:
        """Returns the slot set nearest a step or time (with `latest`: the last one at or
        before it, as a policy encoding every few steps saw it), or None if none."""
        return self._at(schema.SLOTS_TOPIC, pb.SlotSet, convert.slots_from_proto, step, time_ns, latest)

    def iter_slots(self) -> Iterator[tuple[int, SlotSet]]:
        """Yields (sim_time_ns, slot set) in time order."""
        return self._iter(schema.SLOTS_TOPIC, pb.SlotSet, convert.slots_from_proto)

    def affordances(
        self, *, step: int | None = None, time_ns: int | None = None, latest: bool = False
    ) -> AffordancePrediction | None:
        """Returns the affordance prediction nearest a step or time (`latest`: see slots)."""
        return self._at(schema.AFFORDANCES_TOPIC, pb.AffordancePrediction,
                        convert.affordances_from_proto, step, time_ns, latest)

    def iter_affordances(self) -> Iterator[tuple[int, AffordancePrediction]]:
        """Yields (sim_time_ns, affordance prediction) in time order."""
        return self._iter(
            schema.AFFORDANCES_TOPIC, pb.AffordancePrediction, convert.affordances_from_proto
        )

    def latent_names(self) -> list[str]:
        """Names of the recorded latents."""
        n = len(schema.LATENT_TOPIC_PREFIX)
        return sorted(
            t[n:] for t in self._mcap.channels if t.startswith(schema.LATENT_TOPIC_PREFIX)
        )

    def latent(
        self, name: str, *, step: int | None = None, time_ns: int | None = None, latest: bool = False
    ) -> Latent | None:
        """Returns the latent of model `name` nearest a step or time (`latest`: see slots).

        In schema 1 files, which do not record a latent's camera, `camera` is inferred
        (see `legacy_latent_camera`)."""
        return self._at(schema.latent_topic(name), pb.Latent, self._latent_from_proto, step,
                        time_ns, latest)

    def iter_latents(self, name: str) -> Iterator[tuple[int, Latent]]:
        """Yields (sim_time_ns, latent) of model `name` in time order (camera as in `latent`)."""
        return self._iter(schema.latent_topic(name), pb.Latent, self._latent_from_proto)

    def _latent_from_proto(self, msg: pb.Latent) -> Latent:
        latent = convert.latent_from_proto(msg)
        if not latent.camera and self.schema_version == 1:
            latent.camera = self.legacy_latent_camera
        return latent

    @cached_property
    def legacy_latent_camera(self) -> str:
        """The camera a schema 1 file's latents came from, which such files do not record.

        `record --encoder` fed every model the same camera: the camera of the file's slot
        sets if it has any, else the run manifest's `encoders.encoder_camera` beside the
        file; "" when neither says (then the camera is unknown).
        """
        first = self._at(schema.SLOTS_TOPIC, pb.SlotSet, convert.slots_from_proto, 0, None)
        if first is not None and first.camera:
            return first.camera
        try:
            config = read_manifest(self.path.parent).get("config") or {}
        except RecorderError:
            return ""
        encoders = config.get("encoders") if isinstance(config, dict) else None
        camera = encoders.get("encoder_camera") if isinstance(encoders, dict) else None
        return camera if isinstance(camera, str) else ""

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Closes the file (safe to call twice)."""
        self._mcap.close()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_episode(path: str | os.PathLike[str], *, validate_crcs: bool = False) -> Episode:
    """Opens one episode, reading only its summary section and metadata.

    A `.partial` episode (never finished) opens too, with `summary=None`; if it has no
    summary section it is rebuilt from its complete chunks.

    Args:
        path: The episode file.
        validate_crcs: Check each chunk's CRC as it is read (slower; `check` always does).

    Raises:
        PathNotFoundError: The path does not exist.
        NotAnEpisodeError: A folder, an empty file, not MCAP, or MCAP without rolldeck metadata.
        CorruptEpisodeError: Truncated or damaged.
        SchemaVersionError: Written by a schema version this code does not read.
    """
    path = Path(path)
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise NotAnEpisodeError(f"{path}: a folder, not an episode file (open it as a run)")
    index = McapIndex.open(
        path, allow_recovery=path.name.endswith(schema.PARTIAL_SUFFIX), validate_crcs=validate_crcs
    )
    try:
        return Episode(path, index)
    except BaseException:
        index.close()
        raise


@dataclass
class Run:
    """A run folder: finished episodes, incomplete ones, and the manifest.

    Attributes:
        path: The folder.
        manifest: The parsed `run.json`, or None if the folder has none.
        episode_paths: Finished episodes (`*.mcap`), sorted by name.
        incomplete_paths: Episodes that never finished (`*.mcap.partial`), sorted.
    """

    path: Path
    manifest: dict[str, Any] | None
    episode_paths: list[Path]
    incomplete_paths: list[Path]

    def episodes(self) -> Iterator[Episode]:
        """Opens the finished episodes one at a time (each closed after its iteration)."""
        for p in self.episode_paths:
            with open_episode(p) as ep:
                yield ep

    def open(self, i: int) -> Episode:
        """Opens the i-th finished episode (by file name order)."""
        return open_episode(self.episode_paths[i])


def open_run(path: str | os.PathLike[str]) -> Run:
    """Opens a run folder (no episode is read yet).

    Raises:
        PathNotFoundError: The path does not exist.
        NotARunError: Not a folder, or a folder with neither episodes nor `run.json`.
        ManifestError: `run.json` exists but is unreadable or of an unknown version.
    """
    path = Path(path)
    if not path.exists():
        raise PathNotFoundError(f"{path}: no such folder")
    if not path.is_dir():
        raise NotARunError(f"{path}: a file, not a run folder")
    done = sorted(p for p in path.glob("*.mcap") if p.is_file())
    partial = sorted(p for p in path.glob("*.mcap" + schema.PARTIAL_SUFFIX) if p.is_file())
    has_manifest = (path / MANIFEST_NAME).exists()
    if not (done or partial or has_manifest):
        raise NotARunError(f"{path}: not a run folder (no {MANIFEST_NAME}, no episodes)")
    return Run(path, read_manifest(path) if has_manifest else None, done, partial)
