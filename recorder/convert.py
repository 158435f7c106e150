"""The one place that converts records to their wire form (protobuf, MCAP metadata) and back.

Every recorded type has a `*_to_*` and a `*_from_*` function, and a round-trip test in
`tests/recorder/test_convert.py`. Steps, poses and perception messages are converted
here; images and calibrations in `recorder.convert_images`, metadata in
`recorder.metadata`, and this module re-exports their names, so writers and readers call
`recorder.convert` (or `recorder.decode.decode` for a message's bytes) and nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from recorder import schema
from recorder.convert_images import calibration_from_proto as calibration_from_proto
from recorder.convert_images import calibration_to_proto as calibration_to_proto
from recorder.convert_images import depth_to_proto as depth_to_proto
from recorder.convert_images import raw_image_from_proto as raw_image_from_proto
from recorder.convert_images import rgb_from_proto as rgb_from_proto
from recorder.convert_images import rgb_to_proto as rgb_to_proto
from recorder.convert_images import segmentation_to_proto as segmentation_to_proto
from recorder.errors import CorruptEpisodeError
from recorder.metadata import body_names_from_metadata as body_names_from_metadata
from recorder.metadata import check_schema_version as check_schema_version
from recorder.metadata import info_from_metadata as info_from_metadata
from recorder.metadata import info_to_metadata as info_to_metadata
from recorder.metadata import scene_from_mcap as scene_from_mcap
from recorder.metadata import scene_to_mcap as scene_to_mcap
from recorder.metadata import summary_from_metadata as summary_from_metadata
from recorder.metadata import summary_to_metadata as summary_to_metadata
from recorder.proto import rolldeck_pb2 as pb
from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    CameraInfo,
    Latent,
    ModelSource,
    SlotSet,
    Step,
)

_DTYPES: dict[int, np.dtype[Any]] = {
    pb.Tensor.FLOAT32: np.dtype("<f4"),
    pb.Tensor.FLOAT64: np.dtype("<f8"),
    pb.Tensor.UINT8: np.dtype("u1"),
    pb.Tensor.UINT16: np.dtype("<u2"),
    pb.Tensor.INT32: np.dtype("<i4"),
    pb.Tensor.INT64: np.dtype("<i8"),
}
_DTYPE_CODES: dict[str, int] = {dt.str.lstrip("<|"): code for code, dt in _DTYPES.items()}
_NS = 1_000_000_000


# ----------------------------------------------------------------------------- steps


def step_to_proto(step: Step) -> pb.Step:
    """Encodes a step as a `rolldeck.Step` message."""
    chunk = step.action_chunk
    return pb.Step(
        index=step.index,
        sim_time_ns=step.sim_time_ns,
        joint_pos=np.asarray(step.joint_pos, np.float64).tolist(),
        joint_vel=np.asarray(step.joint_vel, np.float64).tolist(),
        gripper=float(step.gripper),
        action=np.asarray(step.action, np.float64).tolist(),
        action_chunk=[] if chunk is None else np.asarray(chunk, np.float64).ravel().tolist(),
        action_chunk_rows=0 if chunk is None else int(np.shape(chunk)[0]),
        reward=float(step.reward),
        reward_terms=step.reward_terms,
        events=step.events,
    )


def _floats(values: Sequence[float]) -> np.ndarray:
    """A repeated double field as a (N,) float64 array (`np.fromiter`: about 4x faster than
    `np.array` on a protobuf container)."""
    return np.fromiter(values, np.float64, len(values))


def step_from_proto(msg: pb.Step) -> Step:
    """Decodes a `rolldeck.Step` message."""
    chunk = None
    if msg.action_chunk_rows:
        chunk = _floats(msg.action_chunk).reshape(msg.action_chunk_rows, -1)
    return Step(
        index=msg.index,
        sim_time_ns=msg.sim_time_ns,
        joint_pos=_floats(msg.joint_pos),
        joint_vel=_floats(msg.joint_vel),
        gripper=msg.gripper,
        action=_floats(msg.action),
        action_chunk=chunk,
        reward=msg.reward,
        reward_terms=dict(msg.reward_terms),
        events=tuple(msg.events),
    )


# ----------------------------------------------------------------------------- poses


class PoseEncoder:
    """Builds the per-step `foxglove.FrameTransforms` for a fixed set of frames.

    The message (frame names, camera extrinsics) is built once; each step only refreshes
    the timestamps and the body poses, so encoding costs one pass over (N, 7) floats.

    Args:
        body_names: Child frame of every body, in `BodyPoses` order.
        cameras: Cameras whose (fixed) world pose follows the bodies, child frame = name.
    """

    def __init__(self, body_names: Sequence[str], cameras: Sequence[CameraInfo]) -> None:
        self._num_bodies = len(body_names)
        self._msg = FrameTransforms()
        for name in body_names:
            tf = self._msg.transforms.add(parent_frame_id=schema.WORLD_FRAME, child_frame_id=name)
            tf.rotation.w = 1.0
        for cam in cameras:
            tf = self._msg.transforms.add(
                parent_frame_id=schema.WORLD_FRAME, child_frame_id=cam.name
            )
            tf.translation.x, tf.translation.y, tf.translation.z = cam.position
            w, x, y, z = cam.wxyz
            tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = x, y, z, w
        self._transforms = list(self._msg.transforms)

    def encode(self, poses: BodyPoses, sim_time_ns: int) -> bytes:
        """Returns the serialized FrameTransforms for one step.

        Args:
            poses: The bodies' world poses, (N, 3) positions and (N, 4) wxyz.
            sim_time_ns: Simulation time of the step.

        Raises:
            ValueError: The poses do not have one row per body.
        """
        position, wxyz = np.asarray(poses.position), np.asarray(poses.wxyz)
        if len(position) != self._num_bodies or len(wxyz) != self._num_bodies:
            raise ValueError(
                f"poses have {len(position)} positions and {len(wxyz)} rotations, "
                f"scene has {self._num_bodies} bodies"
            )
        sec, nsec = divmod(sim_time_ns, _NS)
        rows = np.concatenate([position, wxyz], axis=1).tolist()  # (N, 7) px py pz qw qx qy qz
        for tf, (px, py, pz, qw, qx, qy, qz) in zip(self._transforms, rows, strict=False):
            t, r = tf.translation, tf.rotation
            t.x, t.y, t.z, r.w, r.x, r.y, r.z = px, py, pz, qw, qx, qy, qz
        for tf in self._transforms:
            tf.timestamp.seconds, tf.timestamp.nanos = sec, nsec
        return self._msg.SerializeToString()


def poses_from_proto(msg: FrameTransforms, num_bodies: int | None = None) -> BodyPoses:
    """Decodes the body poses of a FrameTransforms message.

    Args:
        msg: The message; its first `num_bodies` transforms are the bodies, then come the
            cameras.
        num_bodies: Number of bodies (`len(SceneBundle.body_names)`); None decodes every
            transform (bodies, then cameras), as `recorder.decode.decode` does.

    Returns:
        (N, 3) positions and (N, 4) wxyz orientations, float64.
    """
    values: list[float] = []
    for tf in msg.transforms[:num_bodies]:
        t, r = tf.translation, tf.rotation
        values += (t.x, t.y, t.z, r.w, r.x, r.y, r.z)
    rows = np.array(values, np.float64).reshape(-1, 7)  # (N, 7) px py pz qw qx qy qz
    return BodyPoses(position=rows[:, :3].copy(), wxyz=rows[:, 3:].copy())


# ----------------------------------------------------------------------------- perception


def tensor_to_proto(arr: np.ndarray | None) -> pb.Tensor | None:
    """Encodes an array (row-major, little-endian) as a `rolldeck.Tensor`; None stays None."""
    if arr is None:
        return None
    arr = np.asarray(arr)
    code = _DTYPE_CODES.get(arr.dtype.str.lstrip("<|"))
    if code is None:
        raise ValueError(f"unsupported tensor dtype {arr.dtype}")
    return pb.Tensor(
        shape=arr.shape, dtype=code, data=np.ascontiguousarray(arr, _DTYPES[code]).tobytes()
    )


def tensor_from_proto(msg: pb.Tensor) -> np.ndarray:
    """Decodes a `rolldeck.Tensor` (read-only view of the message bytes)."""
    if msg.dtype not in _DTYPES:
        raise CorruptEpisodeError(f"unknown tensor dtype code {msg.dtype}")
    return np.frombuffer(msg.data, _DTYPES[msg.dtype]).reshape(tuple(msg.shape))


def _opt(msg: Any, field: str) -> np.ndarray | None:
    return tensor_from_proto(getattr(msg, field)) if msg.HasField(field) else None


def source_to_proto(source: ModelSource | None) -> pb.ModelSource | None:
    """Encodes a ModelSource; None stays None."""
    if source is None:
        return None
    return pb.ModelSource(
        model=source.model,
        checkpoint_sha256=source.checkpoint_sha256,
        input_width=source.input_width,
        input_height=source.input_height,
        input=source.input,
    )


def source_from_proto(msg: Any) -> ModelSource | None:
    """Decodes the `source` field of a perception message (None when absent).

    Raises:
        CorruptEpisodeError: The recorded input kind is not one of `MODEL_INPUTS`.
    """
    if not msg.HasField("source"):
        return None
    src = msg.source
    try:
        return ModelSource(src.model, src.checkpoint_sha256, src.input_width, src.input_height,
                           src.input or "rgb")  # fmt: skip
    except ValueError as err:
        raise CorruptEpisodeError(f"{msg.DESCRIPTOR.name}.source: {err}") from err


def slots_to_proto(rec: SlotSet) -> pb.SlotSet:
    """Encodes a SlotSet."""
    return pb.SlotSet(
        camera=rec.camera,
        slots=tensor_to_proto(rec.slots),
        masks=tensor_to_proto(rec.masks),
        assignment=tensor_to_proto(rec.assignment),
        source=source_to_proto(rec.source),
    )


def slots_from_proto(msg: pb.SlotSet) -> SlotSet:
    """Decodes a SlotSet (schema 1 messages have no source: None)."""
    return SlotSet(
        camera=msg.camera,
        slots=tensor_from_proto(msg.slots),
        masks=tensor_from_proto(msg.masks),
        assignment=_opt(msg, "assignment"),
        source=source_from_proto(msg),
    )


def affordances_to_proto(rec: AffordancePrediction) -> pb.AffordancePrediction:
    """Encodes an AffordancePrediction."""
    return pb.AffordancePrediction(
        camera=rec.camera,
        slot_ids=tensor_to_proto(rec.slot_ids),
        probabilities=tensor_to_proto(rec.probabilities),
        source=source_to_proto(rec.source),
    )


def affordances_from_proto(msg: pb.AffordancePrediction) -> AffordancePrediction:
    """Decodes an AffordancePrediction (schema 1 messages have no source: None)."""
    return AffordancePrediction(
        camera=msg.camera,
        slot_ids=tensor_from_proto(msg.slot_ids),
        probabilities=tensor_from_proto(msg.probabilities),
        source=source_from_proto(msg),
    )


def latent_to_proto(rec: Latent) -> pb.Latent:
    """Encodes a Latent."""
    return pb.Latent(
        name=rec.name,
        mean=tensor_to_proto(rec.mean),
        logvar=tensor_to_proto(rec.logvar),
        reconstruction=tensor_to_proto(rec.reconstruction),
        camera=rec.camera,
        source=source_to_proto(rec.source),
    )


def latent_from_proto(msg: pb.Latent) -> Latent:
    """Decodes a Latent (schema 1 messages have camera "" and no source)."""
    return Latent(
        name=msg.name,
        mean=tensor_from_proto(msg.mean),
        logvar=tensor_from_proto(msg.logvar),
        reconstruction=_opt(msg, "reconstruction"),
        camera=msg.camera,
        source=source_from_proto(msg),
    )
