"""`RerunSink`: the Rerun output of an episode (the Rerun `Sink`), logged column by column.

Rows handed to `write_*` are buffered and sent with `rr.send_columns` every `flush_every`
steps (columnar logging is ~10x faster than `rr.log` per row), so the same sink serves a
file export (`mode="save"`, large batches) and a live viewer (`"spawn"`/`"connect"`, small
batches). Entity layout:

* `world/bodies/<body>`: `Transform3D` per step; its meshes (static `Mesh3D`) below it;
* `world/static/<k>`: static scenery meshes; `world/cameras/<cam>`: fixed pose + `Pinhole`,
  with `rgb`, `depth` (uint16 mm), `segmentation` (and `slots`, the slot masks' argmax) images below
  (`rgb` is an `EncodedImage` of the recorded JPEG/PNG bytes when given an `EncodedFrame`,
  as a replay does, else a raw `Image`);
* `reward`, `reward_terms/<name>`, `affordances/slot_<k>` (bars and probabilities),
  `latents/<name>/mean`, `latents/<name>/reconstruction`, `events`;
* an `AnnotationContext` at the root names every segmentation id and slot.

The recorder knows no MJCF compiler, so meshes are given by the caller (`meshes=`, e.g.
`recorder.scene_meshes.scene_meshes(model, data, scene.body_names).parts` of the compiled
MJCF); without them bodies show as axes only. What is logged once (layout, class names,
meshes, cameras) is `recorder.rerun_static`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from recorder.closing import Closing
from recorder.errors import WriterStateError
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
from recorder.rerun_columns import DEPTH_UNITS_PER_METRE as DEPTH_UNITS_PER_METRE
from recorder.rerun_columns import MEDIA_TYPES as MEDIA_TYPES
from recorder.rerun_columns import EncodedFrame as EncodedFrame
from recorder.rerun_columns import byte_rows, image_bytes
from recorder.rerun_columns import depth_mm as depth_mm
from recorder.rerun_static import SLOT_CLASS_BASE as SLOT_CLASS_BASE
from recorder.rerun_static import MeshLike, blueprint, log_static, xyzw
from recorder.safe_files import write_atomic

Mode = Literal["spawn", "connect", "save", "stdout"]

class RerunSink(Closing):
    """Logs one episode to Rerun: a file, a spawned viewer, or a running one.

    Example:
        with RerunSink(info, scene, mode="save", path="ep.rrd", meshes=parts) as sink:
            for step, poses, frames in rollout:
                sink.write_step(step, poses, frames)
            sink.finish(summary)

    Args:
        info: The episode's facts.
        scene: The scene (its `body_names` order the poses).
        mode: "save" (write `path`), "spawn" (start a viewer), "connect" (to `url`) or
            "stdout" (a Rerun data loader's output, read by the viewer that ran it). "save"
            keeps the recording in memory and writes it whole by `close` (temporary file
            renamed over `path`, never through a link; an error names the file): a killed
            or failed export leaves the previous file as it was. Rerun's own file sink is
            not used: it follows links, leaves a cut file and can hang on a full disk.
        path: The .rrd file for mode "save".
        url: gRPC URL of a running viewer for mode "connect" (None: Rerun's default).
        meshes: Meshes to draw, attached to recorded bodies (static if `body` is None).
        recording_id: Rerun recording id (default: task, seed and episode index).
        flush_every: Steps buffered before a columnar send (default 200 saving, 1 live).
        application_id: Rerun application id (a loader is given the viewer's).

    Raises:
        ValueError: Bad mode, or mode "save" without a path.
        ImportError: rerun-sdk is not installed.
        OSError: (`close`) mode "save" cannot write `path`.
    """

    def __init__(
        self,
        info: EpisodeInfo,
        scene: SceneBundle,
        *,
        mode: Mode,
        path: str | os.PathLike[str] | None = None,
        url: str | None = None,
        meshes: Sequence[MeshLike] | None = None,
        recording_id: str | None = None,
        flush_every: int | None = None,
        application_id: str = "rolldeck",
    ) -> None:
        import rerun as rr

        if mode not in ("spawn", "connect", "save", "stdout"):
            raise ValueError(f"mode must be spawn, connect, save or stdout, got {mode!r}")
        if mode == "save" and path is None:
            raise ValueError("mode 'save' needs a path")
        if flush_every is not None and flush_every < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        self._rr = rr
        self.info = info
        self.scene = scene
        self.path = None if path is None else Path(path)
        self._flush_every = flush_every or (200 if mode in ("save", "stdout") else 1)
        self._closed = False
        self._finished = False
        rid = recording_id or f"{info.task}-seed{info.seed}-ep{info.episode_index}"
        self.rec = rr.RecordingStream(application_id, recording_id=rid)
        layout = blueprint(info)
        self._memory = self.rec.binary_stream() if mode == "save" else None
        self._abandoned = False
        if self._memory is not None:
            self.rec.send_blueprint(layout, make_active=False, make_default=True)
        elif mode == "stdout":
            self.rec.stdout(default_blueprint=layout)
        elif mode == "spawn":
            self.rec.spawn(default_blueprint=layout)
        else:
            self.rec.connect_grpc(url, default_blueprint=layout)
        self._steps: list[Step] = []
        self._poses: list[BodyPoses] = []
        self._frames: list[tuple[CameraFrame | EncodedFrame, ...]] = []
        self._perception: list[tuple[int, SlotSet | AffordancePrediction | Latent]] = []
        self._last_step = 0
        self._time_to_step: dict[int, int] = {}
        self._encoded: dict[str, bool] = {}
        log_static(self.rec, info, meshes or ())

    # ------------------------------------------------------------------ Sink

    def _live(self) -> None:
        if self._closed or self._finished:
            raise WriterStateError("RerunSink: written after finish/close")

    def write_step(
        self, step: Step, poses: BodyPoses, frames: tuple[CameraFrame | EncodedFrame, ...]
    ) -> None:
        """Buffers one step; sends the buffered columns every `flush_every` steps.

        Raises:
            ValueError: A camera given `CameraFrame`s (raw RGB) and `EncodedFrame`s: each
                camera's `rgb` is one kind of image for the whole episode.
        """
        self._live()
        for frame in frames:
            encoded = isinstance(frame, EncodedFrame)
            if self._encoded.setdefault(frame.camera, encoded) != encoded:
                raise ValueError(f"camera {frame.camera!r}: EncodedFrame and CameraFrame "
                                 "in one episode")  # fmt: skip
        self._time_to_step[step.sim_time_ns] = step.index
        self._last_step = step.index
        self._steps.append(step)
        self._poses.append(poses)
        self._frames.append(frames)
        if len(self._steps) >= self._flush_every:
            self.flush()

    def write_slots(self, sim_time_ns: int, record: SlotSet, *, variant: str | None = None) -> None:
        """Buffers a slot set (sent as the argmax `slots` segmentation of its camera); a slot
        variant shares the spatial set's masks, so it adds nothing to show and is skipped."""
        self._live()
        if variant is None:
            self._perception.append((sim_time_ns, record))

    def write_affordances(self, sim_time_ns: int, record: AffordancePrediction, *, variant: str | None = None) -> None:
        """Buffers affordance predictions (bars and probability series per slot); a slot
        variant's are skipped, like its slots."""
        self._live()
        if variant is None:
            self._perception.append((sim_time_ns, record))

    def write_latent(self, sim_time_ns: int, record: Latent) -> None:
        """Buffers a latent (means as series, reconstruction as an image)."""
        self._live()
        self._perception.append((sim_time_ns, record))

    def finish(self, summary: EpisodeSummary) -> None:
        """Sends what is buffered plus the summary, and closes the sink."""
        self._live()
        self.flush()
        rr = self._rr
        text = (
            f"**{self.info.task}** seed {self.info.seed}, policy {self.info.policy}: "
            f"{'success' if summary.success else 'failure'}, reward {summary.reward:g}, "
            f"{summary.length} steps"
        )
        rr.log(
            "summary",
            rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
            static=True,
            recording=self.rec,
        )
        self._finished = True
        self.close()

    def close(self) -> None:
        """Sends what is buffered and closes the stream (safe to call twice); mode "save"
        then writes the file, unless the sink was left by an exception (`with`)."""
        if self._closed:
            return
        data = None
        try:
            if not self._finished and not self._abandoned:
                self.flush()
            self.rec.flush()
            if self._memory is not None:
                data = self._memory.read(flush=True)
            self.rec.disconnect()
        finally:
            self._closed = True
        if data is not None and self.path is not None and not self._abandoned:
            write_atomic(self.path, data)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        """Closes; an exception abandons the recording (mode "save" writes nothing)."""
        self._abandoned = exc_type is not None
        self.close()

    # ------------------------------------------------------------------ columns

    def _index(self, steps: np.ndarray, times_ns: np.ndarray) -> list[object]:
        rr = self._rr
        return [
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("sim_time", duration=times_ns.astype("timedelta64[ns]")),
        ]

    def flush(self) -> None:
        """Sends every buffered row as columns."""
        if self._steps:
            self._send_steps(self._steps, self._poses, self._frames)
            self._steps, self._poses, self._frames = [], [], []
        if self._perception:
            self._send_perception(self._perception)
            self._perception = []

    def _send(self, entity: str, index: list[object], columns: object) -> None:
        self._rr.send_columns(entity, indexes=index, columns=columns, recording=self.rec)

    def _send_images(self, entity: str, index: list[object], archetype: type, images: np.ndarray,
                     color_model: str, datatype: str, **fields: object) -> None:
        """(n, H, W[, C]) images as one buffer column of `archetype` (Image, DepthImage,
        SegmentationImage), their format (and `fields`, e.g. depth's `meter`) logged static."""
        n, h, w = images.shape[:3]
        fmt = self._rr.components.ImageFormat(width=w, height=h, color_model=color_model, channel_datatype=datatype)
        self._rr.log(entity, archetype.from_fields(format=fmt, **fields), static=True, recording=self.rec)
        self._send(entity, index, archetype.columns(buffer=byte_rows(image_bytes(images, n))))

    def _send_encoded(self, entity: str, index: list[object], frames: list[EncodedFrame]) -> None:
        """The recorded image bytes as an `EncodedImage` column (its media type logged once
        when every frame has the same format)."""
        rr = self._rr
        types = [MEDIA_TYPES.get(f.rgb_format.lower(), f"image/{f.rgb_format}") for f in frames]
        blobs = [f.rgb for f in frames]
        if len(set(types)) == 1:
            rr.log(entity, rr.EncodedImage.from_fields(media_type=types[0]), static=True,
                   recording=self.rec)  # fmt: skip
            self._send(entity, index, rr.EncodedImage.columns(blob=byte_rows(blobs)))
        else:
            self._send(
                entity, index, rr.EncodedImage.columns(blob=byte_rows(blobs), media_type=types)
            )

    def _send_steps(
        self,
        steps: list[Step],
        poses: list[BodyPoses],
        frames: list[tuple[CameraFrame | EncodedFrame, ...]],
    ) -> None:
        rr = self._rr
        n = len(steps)
        idx = self._index(
            np.array([s.index for s in steps], np.int64),
            np.array([s.sim_time_ns for s in steps], np.int64),
        )
        self._send("reward", idx, rr.Scalars.columns(scalars=np.array([s.reward for s in steps])))
        for name in sorted({k for s in steps for k in s.reward_terms}):
            values = np.array([s.reward_terms.get(name, np.nan) for s in steps])
            self._send(f"reward_terms/{name}", idx, rr.Scalars.columns(scalars=values))
        positions = np.stack([p.position for p in poses]).astype(np.float32)  # (n, B, 3)
        quats = xyzw(np.stack([p.wxyz for p in poses]))  # (n, B, 4)
        for b, body in enumerate(self.scene.body_names):
            self._send(
                f"world/bodies/{body}",
                idx,
                rr.Transform3D.columns(translation=positions[:, b], quaternion=quats[:, b]),
            )
        framed = [i for i, f in enumerate(frames) if f]  # steps without frames: `frame_every`
        if len(framed) < n:
            idx = self._index(np.array([steps[i].index for i in framed], np.int64),
                              np.array([steps[i].sim_time_ns for i in framed], np.int64))
            frames, n = [frames[i] for i in framed], len(framed)
        for c, cam in enumerate(self.info.cameras if n else ()):
            base = f"world/cameras/{cam.name}"
            column = [f[c] for f in frames]
            if self._encoded.get(cam.name):
                self._send_encoded(f"{base}/rgb", idx, column)  # type: ignore[arg-type]
            else:
                rgb = np.stack([f.rgb for f in column])  # type: ignore[union-attr]  # (n, H, W, 3)
                self._send_images(f"{base}/rgb", idx, rr.Image, rgb, "RGB", "U8")
            if all(f.depth is not None for f in column):
                depth = depth_mm(np.stack([f.depth for f in column]))  # (n, H, W)
                self._send_images(f"{base}/depth", idx, rr.DepthImage, depth, "L", "U16",
                                  meter=DEPTH_UNITS_PER_METRE)
            if all(f.segmentation is not None for f in column):
                seg = np.stack([f.segmentation for f in column]).astype(np.uint16)
                self._send_images(f"{base}/segmentation", idx, rr.SegmentationImage, seg, "L", "U16")
        events = [(s.index, s.sim_time_ns, "; ".join(s.events)) for s in steps if s.events]
        if events:
            ev = self._index(np.array([e[0] for e in events]), np.array([e[1] for e in events]))
            self._send("events", ev, rr.TextLog.columns(text=[e[2] for e in events]))

    def _send_perception(
        self, rows: list[tuple[int, SlotSet | AffordancePrediction | Latent]]
    ) -> None:
        rr = self._rr
        groups: dict[str, list[tuple[int, np.ndarray]]] = {}
        for t, rec in rows:
            if isinstance(rec, SlotSet):
                hard = (np.argmax(rec.masks, axis=0) + SLOT_CLASS_BASE).astype(np.uint16)
                groups.setdefault(f"world/cameras/{rec.camera}/slots", []).append((t, hard))
            elif isinstance(rec, AffordancePrediction):
                for row, sid in enumerate(np.asarray(rec.slot_ids).tolist()):
                    probs = np.asarray(rec.probabilities[row], np.float64)
                    groups.setdefault(f"affordance_probs/slot_{sid}", []).append((t, probs))
                    rr.set_time("step", sequence=self.step_of(t), recording=self.rec)
                    rr.set_time("sim_time", duration=np.timedelta64(t, "ns"), recording=self.rec)
                    rr.log(f"affordances/slot_{sid}", rr.BarChart(probs), recording=self.rec)
            else:
                groups.setdefault(f"latents/{rec.name}/mean", []).append(
                    (t, np.asarray(rec.mean, np.float64))
                )
                if rec.reconstruction is not None:
                    img = np.asarray(rec.reconstruction)
                    if img.dtype != np.uint8:
                        img = np.clip(img * 255.0, 0, 255).astype(np.uint8)
                    groups.setdefault(f"latents/{rec.name}/reconstruction", []).append((t, img))
        for entity, items in groups.items():
            times = np.array([t for t, _ in items], np.int64)
            idx = self._index(np.array([self.step_of(int(t)) for t in times], np.int64), times)
            data = np.stack([v for _, v in items])
            n = len(items)
            if entity.endswith("/slots"):
                h, w = data.shape[1:3]
                rr.log(
                    entity,
                    rr.SegmentationImage.from_fields(
                        format=rr.components.ImageFormat(
                            width=w, height=h, color_model="L", channel_datatype="U16"
                        ),
                        opacity=0.5,
                    ),
                    static=True,
                    recording=self.rec,
                )
                self._send(
                    entity, idx, rr.SegmentationImage.columns(buffer=byte_rows(image_bytes(data, n)))
                )
            elif entity.endswith("/reconstruction"):
                h, w = data.shape[1:3]
                model = "RGB" if data.ndim == 4 and data.shape[-1] == 3 else "L"
                rr.log(
                    entity,
                    rr.Image.from_fields(
                        format=rr.components.ImageFormat(
                            width=w, height=h, color_model=model, channel_datatype="U8"
                        )
                    ),
                    static=True,
                    recording=self.rec,
                )
                self._send(entity, idx, rr.Image.columns(buffer=byte_rows(data.reshape(n, -1))))
            else:
                width = data.shape[1]
                cols = rr.Scalars.columns(scalars=data.reshape(-1)).partition([width] * n)
                self._send(entity, idx, cols)

    def step_of(self, sim_time_ns: int) -> int:
        """Step index of a simulation time written by `write_step` (else the latest step)."""
        return self._time_to_step.get(sim_time_ns, self._last_step)
