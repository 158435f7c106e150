"""`EpisodeWriter`: writes one episode to an MCAP file (the MCAP `Sink`).

The file is written as `<name>.mcap.partial` and renamed to `<name>.mcap` by `finish`,
so a killed or failed episode stays recognisably incomplete. The `.partial` is created new
(`recorder.safe_files.create_fresh`: a killed run's leftover, or a link planted under that
name, is unlinked first, never written through); a write error (a full disk) names the
file and removes it. Layout: `recorder/SCHEMA.md`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import queue
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from recorder import convert, foxglove_scene, schema, topics
from recorder.closing import Closing
from recorder.conventions import conventions
from recorder.errors import RunDirError, WriterStateError
from recorder.mcap_channels import ChannelTable
from recorder.provenance import provenance
from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    CameraFrame,
    EpisodeInfo,
    EpisodeSummary,
    Latent,
    ModelSource,
    SceneBundle,
    SlotSet,
    Step,
)
from recorder.rerun_static import MeshLike
from recorder.safe_files import NamedWriter, create_fresh, fsync_dir


def partial_path(path: str | os.PathLike[str]) -> Path:
    """Returns the temporary name an episode has while it is being written."""
    path = Path(path)
    return path.with_name(path.name + schema.PARTIAL_SUFFIX)


def _checked_variant(variant: str | None) -> str | None:
    """A slot variant's name as topics take it (None: the spatial slots)."""
    if variant is not None and (not variant or "/" in variant):
        raise ValueError(f"slot variant must be non-empty without '/', got {variant!r}")
    return variant


class EpisodeWriter(Closing):
    """Writes one episode to `path` (zstd chunks, full indexes, chunk and data CRCs).

    At open it writes the `rolldeck.episode` and `rolldeck.scene` metadata and the scene
    attachments; each `write_step` writes the step, the body poses and every camera's
    images and calibration at `log_time = publish_time = step.sim_time_ns`.

    Example:
        with EpisodeWriter(run.episode_path(0), info, scene) as writer:
            for step, poses, frames in rollout:
                writer.write_step(step, poses, frames)
            writer.finish(summary)

    Args:
        path: Final file name (`.../episode_0000.mcap`); must not exist yet.
        info: The episode's facts known at reset.
        scene: The scene to embed (MJCF, meshes, recorded body names).
        image_format: RGB encoding, "png" (lossless) or "jpeg".
        jpeg_quality: JPEG quality 1-100 when `image_format == "jpeg"`.
        chunk_size: Target uncompressed chunk size in bytes; seek cost follows it.
        meshes: The scene's meshes (`recorder.scene_meshes` parts): written once as
            `/scene`, a `foxglove.SceneUpdate` Foxglove's 3D panel draws from the file alone.
        background: Encode and write on a background thread, so image encoding and
            compression overlap the producer's physics and rendering (both release the
            GIL). Arrays handed to `write_*` then belong to the writer: don't modify them.
            Errors of the thread are raised by the next `write_*` or by `finish`.

    Raises:
        ValueError: An option is out of range.
        RunDirError: `path` already exists (a finished episode is never overwritten) or is
            a symbolic link.
        OSError: The temporary file cannot be created or written (`filename` names it; a
            write error also removes it).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        info: EpisodeInfo,
        scene: SceneBundle,
        *,
        image_format: str = "png",
        jpeg_quality: int = 90,
        chunk_size: int = 1 << 20,
        meshes: Sequence[MeshLike] | None = None,
        background: bool = False,
    ) -> None:
        if image_format not in schema.IMAGE_FORMATS:
            raise ValueError(
                f"image_format must be one of {schema.IMAGE_FORMATS}, got {image_format!r}"
            )
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {jpeg_quality}")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        self.path = Path(path)
        self.partial_path = partial_path(self.path)
        if os.path.lexists(self.path):
            raise RunDirError(f"{self.path}: episode already exists; refusing to overwrite it")
        self.info = info
        self.scene = scene
        self._image_format = image_format
        self._jpeg_quality = jpeg_quality
        self._chunk_size = chunk_size
        self._stream: NamedWriter | None = None
        self._writer: Writer | None = None
        self._finished = False
        self._closed = False
        self._channels: ChannelTable | None = None
        self._cameras = {cam.name: cam for cam in info.cameras}
        self._calibrations: dict[str, topics.Calibration] = {}
        self._poses = convert.PoseEncoder(scene.body_names, info.cameras)
        self._queue: queue.Queue[tuple[Callable[..., None], tuple[Any, ...]] | None] | None = None
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None
        self._sources: dict[str, set[tuple[str, ModelSource | None]]] = {}
        self._meshes = tuple(meshes or ())
        self._last_slots: dict[str, tuple[int, SlotSet]] = {}
        try:
            self.begin()
        except BaseException:
            if self._stream is not None:  # nothing worth keeping was written yet
                self._stream.discard()
            self._writer = self._stream = None
            self._closed = True
            raise
        if background:
            self._queue = queue.Queue(maxsize=64)
            self._thread = threading.Thread(target=self._drain, name="rolldeck-writer", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ lifecycle

    def begin(self) -> None:
        """Opens the temporary file and writes the episode's fixed facts (once; idempotent)."""
        if self._writer is not None or self._closed:
            return
        self._stream = create_fresh(self.partial_path)
        self._writer = Writer(
            self._stream,
            chunk_size=self._chunk_size,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile=schema.PROFILE, library=schema.LIBRARY)
        self._writer.add_metadata(schema.EPISODE_METADATA, convert.info_to_metadata(self.info))
        self._writer.add_metadata(schema.PROVENANCE_METADATA, provenance())
        self._writer.add_metadata(schema.CONVENTIONS_METADATA, conventions())
        scene_meta, attachments = convert.scene_to_mcap(self.scene)
        self._writer.add_metadata(schema.SCENE_METADATA, scene_meta)
        for name, media_type, data in attachments:
            self._writer.add_attachment(
                create_time=0, log_time=0, name=name, media_type=media_type, data=data
            )
        self._channels = ChannelTable(self._writer)
        self._channels.register(topics.episode_topics([cam.name for cam in self.info.cameras]))
        for cam in self.info.cameras:
            self._calibrations[cam.name] = convert.calibration_to_proto(cam, 0)
        if self._meshes:
            self._write_now(schema.SCENE_TOPIC, 0, foxglove_scene.scene_update(self._meshes))

    def finish(self, summary: EpisodeSummary) -> Path:
        """Writes the summary, closes the file and renames it to its final name.

        Args:
            summary: The episode's outcome.

        Returns:
            The final path.

        Raises:
            WriterStateError: Already finished or closed.
            OSError: The file cannot be written (it is removed) or renamed.
        """
        self._live()
        self._stop_thread()
        writer = self._live()
        writer.add_metadata(schema.SUMMARY_METADATA, convert.summary_to_metadata(summary))
        self._finished = True
        self._close_file(durable=True)
        os.replace(self.partial_path, self.path)
        fsync_dir(self.path.parent)
        return self.path

    def close(self) -> None:
        """Closes the file. Without `finish`, it keeps its `.partial` name and has no summary.

        The MCAP container is still completed (indexes, footer) when possible, so a failed
        episode can be inspected. Safe to call any number of times.
        """
        if self._closed:
            return
        try:
            self._stop_thread()
        finally:
            self._close_file(durable=False)

    # ------------------------------------------------------------------ background thread

    def _submit(self, fn: Callable[..., None], *args: Any) -> None:
        if self._thread_error is not None:
            raise _thread_failure(self.partial_path, self._thread_error)
        if self._queue is None:
            fn(*args)
        else:
            self._live()
            self._queue.put((fn, args))

    def _drain(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._thread_error is not None:
                continue  # keep consuming so producers never block; the error is reported
            fn, args = item
            try:
                fn(*args)
            except BaseException as err:  # noqa: BLE001 (re-raised in the producer's thread)
                self._thread_error = err

    def _stop_thread(self) -> None:
        """Writes everything queued, stops the thread and re-raises its error, if any."""
        if self._thread is not None and self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
            self._queue = None
        if self._thread_error is not None:
            err, self._thread_error = self._thread_error, None
            raise _thread_failure(self.partial_path, err)

    def _close_file(self, *, durable: bool) -> None:
        """Completes and closes the file; one whose writing failed is removed instead."""
        self._closed = True
        writer, stream = self._writer, self._stream
        self._writer = self._stream = None
        if stream is None:
            return
        if stream.failed:  # reported where it failed; the rest of the file is not worth keeping
            stream.discard()
            return
        try:
            if writer is not None:
                if self._sources:  # finished or not, the file says what produced its outputs
                    writer.add_metadata(schema.PERCEPTION_METADATA, self._perception_metadata())
                writer.finish()
            if durable:
                stream.fsync()
            stream.close()
        except BaseException:
            if stream.failed:
                stream.discard()
            elif not stream.closed:
                stream.close()
            raise

    # ------------------------------------------------------------------ messages

    def write_step(
        self, step: Step, poses: BodyPoses, frames: tuple[CameraFrame, ...] | list[CameraFrame]
    ) -> None:
        """Writes one step at `log_time = publish_time = step.sim_time_ns`.

        Args:
            step: Robot and task state.
            poses: World poses of `scene.body_names`, (N, 3) and (N, 4) wxyz.
            frames: One frame per camera in `info.cameras` (depth or segmentation may be None).

        Raises:
            ValueError: Poses or a frame do not match the scene or camera table.
            WriterStateError: The writer is finished or closed.
        """
        self._submit(self._write_step, step, poses, frames)

    def _write_step(
        self, step: Step, poses: BodyPoses, frames: tuple[CameraFrame, ...] | list[CameraFrame]
    ) -> None:
        writer, ch = self._live(), self._live_channels().channel
        t = int(step.sim_time_ns)
        add = writer.add_message
        add(ch(schema.STEP_TOPIC), t, convert.step_to_proto(step).SerializeToString(), t)
        add(ch(schema.TF_TOPIC), t, self._poses.encode(poses, t), t)
        for frame in frames:
            name = frame.camera
            if name not in self._cameras:
                raise ValueError(f"frame from camera {name!r}, cameras are {sorted(self._cameras)}")
            rgb = convert.rgb_to_proto(
                name, frame.rgb, t, image_format=self._image_format, jpeg_quality=self._jpeg_quality
            )
            add(ch(schema.camera_topic(name, schema.RGB)), t, rgb.SerializeToString(), t)
            if frame.depth is not None:
                data = convert.depth_to_proto(name, frame.depth, t)
                add(ch(schema.camera_topic(name, schema.DEPTH)), t, data, t)
            if frame.segmentation is not None:
                data = convert.segmentation_to_proto(name, frame.segmentation, t)
                add(ch(schema.camera_topic(name, schema.SEGMENTATION)), t, data, t)
            calib = self._calibrations[name]
            calib.timestamp.seconds, calib.timestamp.nanos = divmod(t, 1_000_000_000)
            add(ch(schema.camera_topic(name, schema.CALIBRATION)), t, calib.SerializeToString(), t)

    def write_slots(self, sim_time_ns: int, record: SlotSet, *, variant: str | None = None) -> None:
        """Writes a SlotSet on `/perception/slots`, or a slot variant's on
        `/perception/slots/<variant>` (`schema.SLOT_VARIANT_PREFIX`)."""
        topic = schema.slots_topic(_checked_variant(variant))
        self._note_source(topic, record.camera, record.source)
        self._write(topic, sim_time_ns, convert.slots_to_proto(record))
        if variant is None:
            self._last_slots[record.camera] = (int(sim_time_ns), record)

    def write_affordances(self, sim_time_ns: int, record: AffordancePrediction, *, variant: str | None = None) -> None:
        """Writes an AffordancePrediction on `/perception/affordances`, and, when the slot
        set it scores was written at the same time, its labels on `/camera/<cam>/annotations`;
        with `variant`, the scores of that slot variant's slots on
        `/perception/affordances/<variant>` (no annotations: those follow the spatial slots)."""
        topic = schema.affordances_topic(_checked_variant(variant))
        self._note_source(topic, record.camera, record.source)
        self._write(topic, sim_time_ns, convert.affordances_to_proto(record))
        if variant is not None:
            return
        t, slots = self._last_slots.get(record.camera, (None, None))
        if slots is not None and t == int(sim_time_ns):
            self._submit(self._write_annotations, slots, record, t)

    def _write_annotations(self, slots: SlotSet, record: AffordancePrediction, t: int) -> None:
        msg = foxglove_scene.affordance_annotations(slots, record, t)
        self._write_now(schema.camera_topic(record.camera, schema.ANNOTATIONS), t, msg)

    def write_latent(self, sim_time_ns: int, record: Latent) -> None:
        """Writes a Latent on `/perception/latent/<record.name>`."""
        if not record.name or "/" in record.name:
            raise ValueError(f"latent name must be non-empty without '/', got {record.name!r}")
        topic = schema.latent_topic(record.name)
        self._note_source(topic, record.camera, record.source)
        self._write(topic, sim_time_ns, convert.latent_to_proto(record))

    def _note_source(self, topic: str, camera: str, source: ModelSource | None) -> None:
        """Remembers what produced a topic's messages (a set add per message; serialised
        once, into the `rolldeck.perception` metadata, when the file closes)."""
        self._sources.setdefault(topic, set()).add((camera, source))

    def _perception_metadata(self) -> dict[str, str]:
        out = {}
        for topic, entries in sorted(self._sources.items()):
            rows = [json.dumps({"camera": camera, **(dataclasses.asdict(src) if src else {"model": None})},
                               sort_keys=True) for camera, src in entries]  # fmt: skip
            out[topic] = json.dumps([json.loads(r) for r in sorted(rows)])
        return out

    def _write(self, topic: str, sim_time_ns: int, msg: Any) -> None:
        self._submit(self._write_now, topic, sim_time_ns, msg)

    def _write_now(self, topic: str, sim_time_ns: int, msg: Any) -> None:
        writer, channel = self._live(), self._live_channels().channel(topic)
        t = int(sim_time_ns)
        writer.add_message(channel, t, msg.SerializeToString(), t)

    def _live(self) -> Writer:
        if self._writer is None:
            state = "finished" if self._finished else "closed"
            raise WriterStateError(f"{self.partial_path}: episode writer is already {state}")
        return self._writer

    def _live_channels(self) -> ChannelTable:
        self._live()
        assert self._channels is not None  # set with the writer by `begin`
        return self._channels


def _thread_failure(path: Path, err: BaseException) -> BaseException:
    """What the producer raises for an error of the writer thread: a write error as it is
    (it names the file), anything else as a `WriterStateError`."""
    if isinstance(err, OSError):
        return err
    failure = WriterStateError(f"{path}: background writing failed: {err}")
    failure.__cause__ = err
    return failure

