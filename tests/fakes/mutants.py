"""Damaged copies of recordings, for the readers' and the fuzzer's tests.

`flip_bytes` damages bytes in place (CRCs then disagree); `rewrite` copies an episode
record by record through the mcap writer, letting a function change message payloads or
metadata on the way, so every CRC is valid and only the content is wrong (what only
`check --deep` and the decoders can catch).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

PayloadEdit = Callable[[str, int, bytes], bytes]
"""(topic, message number on that topic, payload) -> the payload to write instead."""


def flip_bytes(src: Path, dst: Path, offsets: list[int], mask: int = 0xFF) -> Path:
    """Copies `src` to `dst` with the bytes at `offsets` XOR-ed with `mask`."""
    data = bytearray(src.read_bytes())
    for offset in offsets:
        data[offset % len(data)] ^= mask
    dst.write_bytes(bytes(data))
    return dst


def rewrite(
    src: Path,
    dst: Path,
    *,
    payload: PayloadEdit | None = None,
    metadata: Callable[[str, dict[str, str]], dict[str, str]] | None = None,
) -> Path:
    """Copies an MCAP file through the writer (valid CRCs), editing payloads and metadata."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None
        records = list(reader.iter_messages(log_time_order=False))
        metas = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    with open(dst, "wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile=header.profile, library=header.library)
        for m in metas:
            writer.add_metadata(m.name, metadata(m.name, dict(m.metadata)) if metadata else dict(m.metadata))
        for a in attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                    dict(c.metadata))  # fmt: skip
                       for cid, c in summary.channels.items()}  # fmt: skip
        counts: dict[str, int] = {}
        for _, channel, message in records:
            k = counts.get(channel.topic, 0)
            counts[channel.topic] = k + 1
            data = payload(channel.topic, k, message.data) if payload else message.data
            writer.add_message(channel_ids[channel.id], message.log_time, data, message.publish_time,
                               message.sequence)  # fmt: skip
        writer.finish()
    return dst


def garbage(seed: int, n: int) -> bytes:
    """`n` seeded random bytes."""
    return np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
