"""`Episode`: typed random access to one recorded episode (what `analysis.replay` opens).

It keeps the indexing and time lookup: metadata and the summary come from the MCAP
summary section, a message is found through the indexes (`analysis.mcap_index`), and its
bytes become a record in the recorder (`recorder.decode`), never here.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import LookupFailedError
from analysis.mcap_index import ChannelIndex, McapIndex
from recorder import convert, schema
from recorder.decode import decode, parse
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, RecorderError
from recorder.metadata import check_schema_version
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
from recorder.run import read_manifest
from recorder.topics import Calibration, kind_of


@dataclass(frozen=True)
class TopicInfo:
    """One topic of an episode.

    Attributes:
        schema: Schema name, e.g. "foxglove.CompressedImage".
        count: Number of messages.
    """

    schema: str
    count: int


def nearest_index(times: np.ndarray, time_ns: int, *, latest: bool = False) -> int:
    """Returns the position in `times` of the time nearest `time_ns` (ties: the earlier).

    Args:
        times: (M,) ascending int64 times, M > 0.
        time_ns: The time looked up.
        latest: Return the last time at or before `time_ns` instead (-1 when there is none).
    """
    if latest:
        return int(np.searchsorted(times, time_ns, side="right")) - 1
    k = int(np.searchsorted(times, time_ns))
    if k == len(times) or (k > 0 and time_ns - times[k - 1] <= times[k] - time_ns):
        k -= 1
    return k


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
            kind = kind_of(topic)
            if kind is not None and name != kind.schema_name:
                raise NotAnEpisodeError(
                    f"{self.path}: topic {topic} has schema {name!r}, expected {kind.schema_name!r}"
                )

    # ------------------------------------------------------------------ facts

    @property
    def schema_version(self) -> int:
        """The episode format version the file was written with (1 or 2)."""
        return check_schema_version(self._mcap.metadata[schema.EPISODE_METADATA], str(self.path))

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
        return self.message_times(schema.STEP_TOPIC)

    def message_times(self, topic: str) -> np.ndarray:
        """(M,) int64 log times of every message of `topic`, ascending (empty if absent)."""
        return self._mcap.channel_index(topic).times

    # ------------------------------------------------------------------ lookups

    def _nearest(
        self, idx: ChannelIndex, *, step: int | None, time_ns: int | None, latest: bool = False
    ) -> int:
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
        return nearest_index(idx.times, time_ns, latest=latest)

    def _decode(self, topic: str, data: bytes) -> Any:
        """The record of one message's bytes (`recorder.decode`), errors naming the file."""
        try:
            record = decode(topic, data)
        except CorruptEpisodeError as err:
            raise CorruptEpisodeError(f"{self.path} {err}") from err
        if topic == schema.STEP_TOPIC:
            n = len(self.info.joint_names)
            if record.joint_pos.shape != (n,) or record.joint_vel.shape != (n,) or record.action.size < n:
                raise CorruptEpisodeError(
                    f"{self.path} {topic}: step {record.index} holds {record.joint_pos.size} joint positions, "
                    f"{record.joint_vel.size} velocities and {record.action.size} actions for {n} joints")
        return record

    def _message(self, topic: str, k: int) -> tuple[int, Any]:
        """(log time, record) of the k-th message of `topic` in time order."""
        t, data = self._mcap.message(self._mcap.channel_index(topic), k)
        return t, self._decode(topic, data)

    def _camera(self, camera: str) -> None:
        if camera not in self._cameras:
            raise LookupFailedError(
                f"{self.path}: no camera {camera!r}; cameras are {sorted(self._cameras)}"
            )

    def step(self, i: int) -> Step:
        """Returns the i-th recorded step (equal to `Step.index` in a contiguous episode)."""
        idx = self._mcap.channel_index(schema.STEP_TOPIC)
        return self._message(schema.STEP_TOPIC, self._nearest(idx, step=i, time_ns=None))[1]

    def steps(self) -> Iterator[Step]:
        """Yields every step in time order."""
        for _, step in self.records(schema.STEP_TOPIC):
            yield step

    def poses(self, step: int) -> BodyPoses:
        """Returns the world poses of `scene.body_names` at a step."""
        idx = self._mcap.channel_index(schema.TF_TOPIC)
        frames = self._message(schema.TF_TOPIC, self._nearest(idx, step=step, time_ns=None))[1]
        n = len(self.body_names)  # the bodies come first, then the cameras
        if len(frames.position) < n or len(frames.wxyz) < n:
            raise CorruptEpisodeError(f"{self.path} {schema.TF_TOPIC}: step {step} holds {len(frames.position)} "
                                      f"poses for {n} bodies")  # fmt: skip
        return BodyPoses(position=frames.position[:n], wxyz=frames.wxyz[:n])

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
        return self._frame_at(camera, self._frame_position(self._mcap.channel_index(rgb_topic), step, time_ns))

    def encoded_rgb(self, camera: str, *, step: int) -> tuple[str, bytes]:
        """The recorded RGB image of a step as it is in the file: (format, encoded bytes),
        e.g. ("jpeg", b"..."), for readers that pass images on without decoding them.

        Raises:
            LookupFailedError: Unknown camera or step out of range.
        """
        self._camera(camera)
        topic = schema.camera_topic(camera, schema.RGB)
        idx = self._mcap.channel_index(topic)
        _, data = self._mcap.message(idx, self._frame_position(idx, step, None))
        try:
            msg = parse(topic, data)
        except RecorderError as err:
            raise CorruptEpisodeError(f"{self.path} {err}") from err
        return str(msg.format), bytes(msg.data)

    def _frame_position(self, idx: ChannelIndex, step: int | None, time_ns: int | None) -> int:
        """The frame shown at a step: the latest at or before its time (an episode recorded
        with `frame_every` > 1 keeps frames on some steps only); at a time: the nearest."""
        return max(self._nearest(idx, step=step, time_ns=time_ns, latest=step is not None), 0)

    @property
    def frame_every(self) -> int:
        """Camera frames were kept on every k-th step and the last (1: every step)."""
        value = self.info.config.get("frame_every", 1)
        return value if isinstance(value, int) and value >= 1 else 1

    def frame_steps(self) -> np.ndarray:
        """Positions of the steps that carry camera frames: all of them, unless recorded with
        `frame_every` > 1; then the steps whose times the first camera's RGB frames carry
        (every k-th and the last, and those a controller decided on, e.g. a macro push)."""
        n, k = self.num_steps, self.frame_every
        if k > 1 and self.info.cameras:
            idx = self._mcap.channel_index(schema.camera_topic(self.info.cameras[0].name, schema.RGB))
            if len(idx.times):
                times = self.step_times()
                pos = np.searchsorted(times, idx.times)
                return np.unique(pos[(pos < n) & (times[np.minimum(pos, n - 1)] == idx.times)])
        keep = np.arange(n) % k == 0
        if n:
            keep[-1] = True
        return np.flatnonzero(keep)

    def _frame_at(self, camera: str, k: int) -> CameraFrame:
        t, rgb = self._message(schema.camera_topic(camera, schema.RGB), k)
        depth, seg = (self._stream_at(camera, s, t) for s in (schema.DEPTH, schema.SEGMENTATION))
        return CameraFrame(camera=camera, rgb=rgb, depth=depth, segmentation=seg)

    def _stream_at(self, camera: str, stream: str, t: int) -> np.ndarray | None:
        topic = schema.camera_topic(camera, stream)
        idx = self._mcap.channel_index(topic)
        j = int(np.searchsorted(idx.times, t))
        return self._message(topic, j)[1] if j < len(idx.times) and idx.times[j] == t else None

    def segmentation(
        self, camera: str, *, step: int | None = None, time_ns: int | None = None
    ) -> np.ndarray | None:
        """The true segmentation of the frame `frame()` would return, decoding nothing else
        (None if not rendered). Raises as `frame`."""
        self._camera(camera)
        idx = self._mcap.channel_index(schema.camera_topic(camera, schema.RGB))
        t = int(idx.times[self._frame_position(idx, step, time_ns)])
        return self._stream_at(camera, schema.SEGMENTATION, t)

    def iter_frames(self, camera: str) -> Iterator[tuple[int, CameraFrame]]:
        """Yields (sim_time_ns, frame) for every frame of a camera, in time order."""
        self._camera(camera)
        idx = self._mcap.channel_index(schema.camera_topic(camera, schema.RGB))
        for k in range(len(idx.times)):
            yield int(idx.times[k]), self._frame_at(camera, k)

    def calibration(self, camera: str) -> Calibration:
        """Returns the first recorded calibration of a camera (`foxglove.CameraCalibration`)."""
        self._camera(camera)
        return self._message(schema.camera_topic(camera, schema.CALIBRATION), 0)[1]

    # ------------------------------------------------------------------ perception

    @property
    def has_slots(self) -> bool:
        """True if the episode has a slot set topic."""
        return schema.SLOTS_TOPIC in self._mcap.channels

    @property
    def has_affordances(self) -> bool:
        """True if the episode has an affordance prediction topic."""
        return schema.AFFORDANCES_TOPIC in self._mcap.channels

    def _record_near(
        self, topic: str, step: int | None, time_ns: int | None, latest: bool = False
    ) -> Any:
        idx = self._mcap.channel_index(topic)
        if len(idx.times) == 0:
            return None
        k = self._nearest(idx, step=step, time_ns=time_ns, latest=latest)
        return None if k < 0 else self._message(topic, k)[1]

    def _record_on(self, topic: str, step: int | None, time_ns: int | None, latest: bool) -> Any:
        """`_record_near` of a topic the episode may not have (None then)."""
        if topic not in self._mcap.channels:
            return None
        return self._record_near(topic, step, time_ns, latest)

    def _names_under(self, prefix: str) -> list[str]:
        """Sorted names of the episode's topics `<prefix><name>`."""
        return sorted(t[len(prefix):] for t in self._mcap.channels if t.startswith(prefix))

    def records(self, topic: str) -> Iterator[tuple[int, Any]]:
        """Yields (log time, record) of every message of any rolldeck topic, in time order.

        Raises:
            UnknownTopicError: Not a rolldeck topic.
            CorruptEpisodeError: A message does not decode.
        """
        idx = self._mcap.channel_index(topic)
        for t, data in self._mcap.iter_messages(idx):
            yield t, self._decode(topic, data)

    def iter_records(self, topics: Sequence[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """Yields (topic, log time, record) of every message of `topics` (default: every
        topic of the episode format in the file), merged in time order, in one pass over
        the file (each chunk decompressed once; `records` makes a pass per topic). Records
        are as `records` gives them.

        Raises:
            UnknownTopicError: A topic given is not a rolldeck topic.
            CorruptEpisodeError: A message does not decode.
        """
        names = [t for t in sorted(self._mcap.channels) if kind_of(t)] if topics is None else list(topics)
        idxs = [self._mcap.channel_index(t) for t in names]
        for i, t, data in self._mcap.iter_merged(idxs):
            yield names[i], t, self._decode(names[i], data)

    def slots(self, *, step: int | None = None, time_ns: int | None = None,
              latest: bool = False, variant: str | None = None) -> SlotSet | None:
        """Returns the slot set nearest a step or time (with `latest`: the last one at or
        before it, as a policy encoding every few steps saw it), or None if none; of a
        slot variant (`slot_variants`) when `variant` is given."""
        return self._record_on(schema.slots_topic(variant), step, time_ns, latest)

    def iter_slots(self, variant: str | None = None) -> Iterator[tuple[int, SlotSet]]:
        """Yields (sim_time_ns, slot set) in time order (of a slot variant if given)."""
        return self.records(schema.slots_topic(variant))

    def slot_variants(self) -> list[str]:
        """Names of the recorded slot variants beside the spatial slots (e.g. "temporal")."""
        return self._names_under(schema.SLOT_VARIANT_PREFIX)

    def affordances(
        self, *, step: int | None = None, time_ns: int | None = None, latest: bool = False,
        variant: str | None = None,
    ) -> AffordancePrediction | None:
        """Returns the affordance prediction nearest a step or time (`latest`: see slots),
        of a slot variant's slots when `variant` is given (`affordance_variants`)."""
        return self._record_on(schema.affordances_topic(variant), step, time_ns, latest)

    def iter_affordances(self, variant: str | None = None) -> Iterator[tuple[int, AffordancePrediction]]:
        """Yields (sim_time_ns, affordance prediction) in time order (of a slot variant's)."""
        return self.records(schema.affordances_topic(variant))

    def affordance_variants(self) -> list[str]:
        """Slot variants whose slots have recorded affordances (e.g. "temporal")."""
        return self._names_under(schema.AFFORDANCE_VARIANT_PREFIX)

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
        latent = self._record_near(schema.latent_topic(name), step, time_ns, latest)
        return None if latent is None else self._with_camera(latent)

    def iter_latents(self, name: str) -> Iterator[tuple[int, Latent]]:
        """Yields (sim_time_ns, latent) of model `name` in time order (camera as in `latent`)."""
        for t, latent in self.records(schema.latent_topic(name)):
            yield t, self._with_camera(latent)

    def _with_camera(self, latent: Latent) -> Latent:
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
        first = self.slots(step=0)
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
