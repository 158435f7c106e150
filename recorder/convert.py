"""The one place that converts records to their wire form (protobuf, MCAP metadata) and back.

Every recorded type has a `*_to_*` and a `*_from_*` function here, and a round-trip test
in `tests/recorder/test_convert.py`. Writers and readers call nothing else to encode.
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import simplejpeg
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from PIL import Image

from recorder import schema
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError, SchemaVersionError
from recorder.proto import rolldeck_pb2 as pb
from recorder.records import (
    AffordancePrediction,
    BodyPoses,
    CameraInfo,
    EpisodeInfo,
    EpisodeSummary,
    Latent,
    ModelSource,
    ObjectInfo,
    SceneBundle,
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


def step_from_proto(msg: pb.Step) -> Step:
    """Decodes a `rolldeck.Step` message."""
    chunk = None
    if msg.action_chunk_rows:
        chunk = np.array(msg.action_chunk, np.float64).reshape(msg.action_chunk_rows, -1)
    return Step(
        index=msg.index,
        sim_time_ns=msg.sim_time_ns,
        joint_pos=np.array(msg.joint_pos, np.float64),
        joint_vel=np.array(msg.joint_vel, np.float64),
        gripper=msg.gripper,
        action=np.array(msg.action, np.float64),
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


def poses_from_proto(msg: FrameTransforms, num_bodies: int) -> BodyPoses:
    """Decodes the body poses of a FrameTransforms message.

    Args:
        msg: The message; its first `num_bodies` transforms are the bodies.
        num_bodies: Number of bodies (`len(SceneBundle.body_names)`).

    Returns:
        (N, 3) positions and (N, 4) wxyz orientations, float64.
    """
    tfs = msg.transforms[:num_bodies]
    pos = np.array([(t.translation.x, t.translation.y, t.translation.z) for t in tfs], np.float64)
    rot = np.array([(t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z) for t in tfs])
    return BodyPoses(position=pos.reshape(-1, 3), wxyz=rot.reshape(-1, 4).astype(np.float64))


# ----------------------------------------------------------------------------- images


def _stamp(msg: Any, frame_id: str, sim_time_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(sim_time_ns, _NS)
    msg.frame_id = frame_id


def rgb_to_proto(
    camera: str,
    rgb: np.ndarray,
    sim_time_ns: int,
    *,
    image_format: str = "png",
    jpeg_quality: int = 90,
) -> CompressedImage:
    """Encodes an (H, W, 3) uint8 image as a `foxglove.CompressedImage` (png or jpeg)."""
    rgb = np.ascontiguousarray(rgb, np.uint8)
    if image_format == "jpeg":
        data = simplejpeg.encode_jpeg(rgb, quality=jpeg_quality, colorspace="RGB")
    elif image_format == "png":
        buf = io.BytesIO()
        Image.fromarray(rgb, "RGB").save(buf, "PNG", compress_level=1)
        data = buf.getvalue()
    else:
        raise ValueError(
            f"image_format must be one of {schema.IMAGE_FORMATS}, got {image_format!r}"
        )
    msg = CompressedImage(data=data, format=image_format)
    _stamp(msg, camera, sim_time_ns)
    return msg


def rgb_from_proto(msg: CompressedImage) -> np.ndarray:
    """Decodes a CompressedImage (jpeg, png or any format Pillow reads) to (H, W, 3) uint8."""
    if msg.format == "jpeg" and simplejpeg.is_jpeg(msg.data):
        return simplejpeg.decode_jpeg(msg.data, colorspace="RGB")
    with Image.open(io.BytesIO(msg.data)) as image:
        return np.asarray(image.convert("RGB"))


def depth_to_proto(camera: str, depth: np.ndarray, sim_time_ns: int) -> bytes:
    """Encodes (H, W) depth in metres as a serialized `32FC1` RawImage."""
    return _raw(camera, np.asarray(depth, "<f4"), schema.DEPTH_ENCODING, sim_time_ns)


def segmentation_to_proto(camera: str, seg: np.ndarray, sim_time_ns: int) -> bytes:
    """Encodes (H, W) uint16 instance ids as a serialized `mono16` RawImage."""
    return _raw(camera, np.asarray(seg, "<u2"), schema.SEGMENTATION_ENCODING, sim_time_ns)


_RAW_DATA_TAG = bytes([(RawImage.DATA_FIELD_NUMBER << 3) | 2])  # length-delimited `data`


def _raw(camera: str, arr: np.ndarray, encoding: str, sim_time_ns: int) -> bytes:
    """Serializes a RawImage without copying the pixels through a message object.

    The header fields are serialized by protobuf; the `data` field is appended as raw
    wire bytes (fields may come in any order on the wire, and parsers merge them).
    """
    height, width = arr.shape
    header = RawImage(width=width, height=height, encoding=encoding, step=width * arr.itemsize)
    _stamp(header, camera, sim_time_ns)
    pixels = np.ascontiguousarray(arr).tobytes()
    return b"".join((header.SerializeToString(), _RAW_DATA_TAG, _varint(len(pixels)), pixels))


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def raw_image_from_proto(msg: RawImage) -> np.ndarray:
    """Decodes a `32FC1` (float32) or `mono16` (uint16) RawImage to (H, W)."""
    dtypes = {schema.DEPTH_ENCODING: "<f4", schema.SEGMENTATION_ENCODING: "<u2"}
    if msg.encoding not in dtypes:
        raise CorruptEpisodeError(f"unexpected RawImage encoding {msg.encoding!r}")
    return np.frombuffer(msg.data, dtypes[msg.encoding]).reshape(msg.height, msg.width)


def calibration_to_proto(cam: CameraInfo, sim_time_ns: int) -> CameraCalibration:
    """Encodes a camera's intrinsics (pinhole, no distortion) as a CameraCalibration."""
    k = [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0]
    p = [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    msg = CameraCalibration(
        width=cam.width,
        height=cam.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=k,
        R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        P=p,
    )
    _stamp(msg, cam.name, sim_time_ns)
    return msg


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


# ----------------------------------------------------------------------------- metadata


def info_to_metadata(info: EpisodeInfo) -> dict[str, str]:
    """Encodes EpisodeInfo as the `rolldeck.episode` metadata map (strings; tables as JSON)."""
    return {
        "schema_version": str(schema.SCHEMA_VERSION),
        "task": info.task,
        "seed": str(info.seed),
        "policy": info.policy,
        "episode_index": str(info.episode_index),
        "control_hz": repr(float(info.control_hz)),
        "encoder": info.encoder or "",
        "config": json.dumps(info.config, sort_keys=True),
        "objects": json.dumps([dataclasses.asdict(o) for o in info.objects]),
        "cameras": json.dumps([dataclasses.asdict(c) for c in info.cameras]),
        "joint_names": json.dumps(list(info.joint_names)),
    }


def check_schema_version(meta: Mapping[str, str], where: str) -> int:
    """Returns the schema version of `rolldeck.episode` metadata, refusing unknown ones.

    Raises:
        SchemaVersionError: The version is missing, malformed or not known.
    """
    raw = meta.get("schema_version", "")
    if not raw.isdigit():
        raise SchemaVersionError(f"{where}: schema_version {raw!r} is not a version number")
    version = int(raw)
    if version not in schema.KNOWN_SCHEMA_VERSIONS:
        newest = max(schema.KNOWN_SCHEMA_VERSIONS)
        hint = "; upgrade rolldeck to read it" if version > newest else ""
        raise SchemaVersionError(
            f"{where}: written with rolldeck schema version {version}, this rolldeck reads "
            f"versions up to {newest}{hint}"
        )
    return version


def info_from_metadata(meta: Mapping[str, str], where: str = "episode") -> EpisodeInfo:
    """Decodes `rolldeck.episode` metadata.

    Raises:
        SchemaVersionError: Unknown schema version.
        NotAnEpisodeError: A field is missing or malformed.
    """
    check_schema_version(meta, where)
    try:
        return EpisodeInfo(
            task=meta["task"],
            seed=int(meta["seed"]),
            policy=meta["policy"],
            episode_index=int(meta["episode_index"]),
            control_hz=float(meta["control_hz"]),
            config=json.loads(meta["config"]),
            objects=tuple(_object(o) for o in json.loads(meta["objects"])),
            cameras=tuple(_camera(c) for c in json.loads(meta["cameras"])),
            joint_names=tuple(json.loads(meta["joint_names"])),
            encoder=meta.get("encoder") or None,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise NotAnEpisodeError(
            f"{where}: malformed {schema.EPISODE_METADATA} metadata ({err!r})"
        ) from err


def _object(d: dict[str, Any]) -> ObjectInfo:
    return ObjectInfo(**{**d, "affordances": tuple(d["affordances"]), "rgba": tuple(d["rgba"])})


def _camera(d: dict[str, Any]) -> CameraInfo:
    return CameraInfo(**{**d, "position": tuple(d["position"]), "wxyz": tuple(d["wxyz"])})


def summary_to_metadata(summary: EpisodeSummary) -> dict[str, str]:
    """Encodes EpisodeSummary as the `rolldeck.episode_summary` metadata map."""
    return {
        "success": "true" if summary.success else "false",
        "reward": repr(float(summary.reward)),
        "length": str(summary.length),
        "terminated": "true" if summary.terminated else "false",
        "extra": json.dumps(summary.extra, sort_keys=True),
    }


def summary_from_metadata(meta: Mapping[str, str], where: str = "episode") -> EpisodeSummary:
    """Decodes `rolldeck.episode_summary` metadata.

    Raises:
        CorruptEpisodeError: A field is missing or malformed.
    """
    try:
        return EpisodeSummary(
            success=meta["success"] == "true",
            reward=float(meta["reward"]),
            length=int(meta["length"]),
            terminated=meta["terminated"] == "true",
            extra={k: float(v) for k, v in json.loads(meta["extra"]).items()},
        )
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise CorruptEpisodeError(
            f"{where}: malformed {schema.SUMMARY_METADATA} metadata ({err!r})"
        ) from err


def scene_to_mcap(scene: SceneBundle) -> tuple[dict[str, str], list[tuple[str, str, bytes]]]:
    """Encodes a SceneBundle as `rolldeck.scene` metadata plus attachments.

    Returns:
        The metadata map and a list of (attachment name, media type, bytes).
    """
    attachments = [(schema.SCENE_ATTACHMENT, "application/xml", scene.mjcf_xml.encode())]
    for name in sorted(scene.assets):
        if "/" in name or "\\" in name:
            raise ValueError(f"scene asset names must be bare file names, got {name!r}")
        attachments.append((schema.ASSET_PREFIX + name, _media_type(name), scene.assets[name]))
    meta = {
        "body_names": json.dumps(list(scene.body_names)),
        "assets": json.dumps(sorted(scene.assets)),
    }
    return meta, attachments


def scene_from_mcap(
    meta: Mapping[str, str], attachments: Mapping[str, bytes], where: str = "episode"
) -> SceneBundle:
    """Decodes `rolldeck.scene` metadata and the scene attachments (name -> bytes).

    Raises:
        CorruptEpisodeError: The metadata or an attachment is missing.
    """
    try:
        names = json.loads(meta["assets"])
        return SceneBundle(
            mjcf_xml=attachments[schema.SCENE_ATTACHMENT].decode(),
            assets={n: attachments[schema.ASSET_PREFIX + n] for n in names},
            body_names=tuple(json.loads(meta["body_names"])),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise CorruptEpisodeError(
            f"{where}: scene incomplete ({err!r} missing or malformed)"
        ) from err


def body_names_from_metadata(meta: Mapping[str, str], where: str = "episode") -> tuple[str, ...]:
    """Returns the recorded body names from `rolldeck.scene` metadata alone.

    Raises:
        CorruptEpisodeError: The metadata is missing or malformed.
    """
    try:
        return tuple(json.loads(meta["body_names"]))
    except (KeyError, TypeError, ValueError) as err:
        raise CorruptEpisodeError(
            f"{where}: {schema.SCENE_METADATA} metadata lacks body_names"
        ) from err


def _media_type(name: str) -> str:
    ext = name.rsplit(".", 1)[-1].lower()
    return {
        "stl": "model/stl",
        "obj": "model/obj",
        "png": "image/png",
        "xml": "application/xml",
        "msh": "application/octet-stream",
    }.get(ext, "application/octet-stream")
