"""Image converters: RGB, depth, segmentation and calibration to foxglove messages and back.

Part of the one conversion layer (`recorder.convert` re-exports every name here).
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import simplejpeg
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from PIL import Image

from recorder import schema
from recorder.errors import CorruptEpisodeError
from recorder.records import CameraInfo

_NS = 1_000_000_000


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


def calibration_from_proto(msg: CameraCalibration) -> CameraCalibration:
    """Returns a CameraCalibration as it is: the foxglove message is the calibration record
    (width, height, K, P, R, D), read by rolldeck and other tools alike."""
    return msg
