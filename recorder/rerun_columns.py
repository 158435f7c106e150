"""The columns a `RerunSink` sends: encoded frames, depth in millimetres, byte rows as Arrow."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

MEDIA_TYPES = {"jpeg": "image/jpeg", "jpg": "image/jpeg", "png": "image/png"}
"""Rerun media types of the image formats a recording's `CompressedImage` names."""


@dataclasses.dataclass(frozen=True)
class EncodedFrame:
    """A `CameraFrame` whose RGB image stays encoded (logged as `rr.EncodedImage`, so a
    replay passes the recorded bytes on without decoding them).

    Attributes:
        camera: Camera name, one of `EpisodeInfo.cameras`.
        rgb_format: The encoding, e.g. "jpeg" or "png" (`CompressedImage.format`).
        rgb: The encoded image bytes.
        depth: (H, W) float32 metres; None if not rendered.
        segmentation: (H, W) uint16 instance ids; None if not rendered.
    """

    camera: str
    rgb_format: str
    rgb: bytes
    depth: np.ndarray | None
    segmentation: np.ndarray | None


DEPTH_UNITS_PER_METRE = 1000.0
"""Depth goes to Rerun as uint16 millimetres, as depth cameras give it (half the bytes of
float32 and far better compressed by the .rrd's LZ4; the MCAP keeps the exact metres)."""


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """Float metres as uint16 millimetres, rounded (0 stays "nothing hit"; past 65.535 m clips)."""
    return np.clip(np.rint(np.asarray(depth, np.float64) * DEPTH_UNITS_PER_METRE), 0, 65535).astype(np.uint16)


def image_bytes(images: np.ndarray, n: int) -> np.ndarray:
    """(n, ...) images as n rows of their raw little-endian bytes: an image buffer column
    is bytes, and handing it uint16/float32 elements would narrow each one to a byte
    (a 64x64 uint16 segmentation arrived as 4,096 bytes of the 8,192 its format says)."""
    little = np.ascontiguousarray(
        images, dtype=images.dtype.newbyteorder("<")
    )  # copies only if needed
    return little.reshape(n, -1).view(np.uint8)


def byte_rows(rows: np.ndarray | Sequence[bytes]) -> object:
    """Rows of bytes ((n, k) uint8, or n `bytes`) as one Arrow `list<uint8>` column, the
    type of Rerun's blobs and image buffers, built without a loop in Python (rerun's own
    conversion of a list of blobs walks it row by row: ~0.5 s for 4,000 small JPEGs)."""
    import pyarrow as pa

    if isinstance(rows, np.ndarray):
        n, k = rows.shape
        offsets = np.arange(n + 1, dtype=np.int64) * k
        values = np.ascontiguousarray(rows).reshape(-1)
    else:
        offsets = np.zeros(len(rows) + 1, np.int64)
        np.cumsum(np.fromiter(map(len, rows), np.int64, len(rows)), out=offsets[1:])
        values = np.frombuffer(b"".join(rows), np.uint8)
    if offsets[-1] >= 2**31:
        raise ValueError(f"{offsets[-1]} bytes in one column; flush more often")
    item = pa.list_(pa.field("item", pa.uint8(), nullable=False))
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), pa.array(values), type=item)
