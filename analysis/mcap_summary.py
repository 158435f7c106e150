"""An indexed MCAP file's summary section, read in one pass, its chunk indexes as arrays.

`read_summary` reads the footer and the summary section (one read), parses its few
schema, channel, statistics, attachment index and metadata index records with the `mcap`
record classes, and its many chunk indexes (one per chunk, most of the summary) with
numpy, all at once, into a `ChunkTable`. `mcap`'s own `get_summary` builds one Python
object per chunk index, which is most of the cost of opening a long episode.
`message_index_entries` parses one channel's message index records (read by
`analysis.mcap_index` from the chunks the table says hold the channel) into arrays.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import AttachmentIndex, Channel, MetadataIndex, Schema, Statistics

from analysis.mcap_integrity import MAGIC
from recorder.errors import CorruptEpisodeError

_OP_SCHEMA, _OP_CHANNEL, _OP_FOOTER, _OP_CHUNK_INDEX = 0x03, 0x04, 0x02, 0x08
_OP_ATTACHMENT_INDEX, _OP_METADATA_INDEX, _OP_STATISTICS = 0x0A, 0x0D, 0x0B
_RECORDS = {
    _OP_SCHEMA: Schema, _OP_CHANNEL: Channel, _OP_ATTACHMENT_INDEX: AttachmentIndex,
    _OP_METADATA_INDEX: MetadataIndex, _OP_STATISTICS: Statistics,
}  # fmt: skip
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, summary_offset_start, crc
_HEAD = struct.Struct("<BQ")  # opcode, length
_INDEX_HEAD = struct.Struct("<BQHI")  # a message index: opcode, length, channel, entry bytes
_OP_MESSAGE_INDEX = 0x07
_MAP_AT = 32  # a chunk index body: 4 u64 (start, end, chunk offset, chunk length), then the map


@dataclass
class ChunkTable:
    """Every chunk index of a file as arrays, one row per chunk in summary order.

    Attributes:
        chunk_start_offsets: (C,) int64 file offsets of the chunk records.
        chunk_lengths: (C,) int64 lengths of the chunk records.
        message_index_lengths: (C,) int64 bytes of message index records after each chunk.
        map_chunks: (E,) int64 chunk number of every (channel, message index offset) entry.
        map_channels: (E,) int64 channel ids of the entries.
        map_offsets: (E,) int64 file offsets of the channels' message index records.
    """

    chunk_start_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    chunk_lengths: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    message_index_lengths: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    map_chunks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    map_channels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    map_offsets: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.chunk_start_offsets)

    def of_channel(self, channel_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(chunk numbers, message index record offsets) of the chunks holding a channel."""
        mine = self.map_channels == channel_id
        return self.map_chunks[mine], self.map_offsets[mine]


@dataclass
class SummarySection:
    """What an indexed file's summary section holds (`mcap.summary.Summary`, but arrays
    for the chunk indexes).

    Attributes:
        schemas: Schema records by id.
        channels: Channel records by id.
        statistics: The statistics record, or None.
        chunks: The chunk indexes.
        attachment_indexes: Attachment index records.
        metadata_indexes: Metadata index records.
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunks: ChunkTable = field(default_factory=ChunkTable)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)


def read_summary(f: BinaryIO, size: int, path: Path) -> SummarySection:
    """Reads the summary section of an MCAP file whose closing magic was checked.

    Raises:
        CorruptEpisodeError: No summary section, or a damaged footer or summary.
        One of `mcap_integrity.DECODE_ERRORS`: A summary record does not parse.
    """
    footer_at = size - len(MAGIC) - _FOOTER.size
    f.seek(footer_at)
    raw = f.read(_FOOTER.size)
    if len(raw) != _FOOTER.size or raw[0] != _OP_FOOTER:
        raise CorruptEpisodeError(f"{path}: damaged MCAP footer")
    summary_start = _FOOTER.unpack(raw)[2]
    if summary_start == 0:
        raise CorruptEpisodeError(f"{path}: MCAP without a summary section")
    if not len(MAGIC) <= summary_start <= footer_at:
        raise CorruptEpisodeError(f"{path}: damaged MCAP footer")
    f.seek(summary_start)
    buf = f.read(footer_at - summary_start)
    out = SummarySection()
    chunk_at: list[int] = []
    pos = 0
    while pos < len(buf):
        op, length = _HEAD.unpack_from(buf, pos)
        end = pos + _HEAD.size + length
        if end > len(buf):
            raise CorruptEpisodeError(f"{path}: summary record runs past the footer")
        if op == _OP_CHUNK_INDEX:
            chunk_at.append(pos)
        elif op in _RECORDS:
            record = _RECORDS[op].read(ReadDataStream(io.BytesIO(buf[pos + _HEAD.size : end])))
            if isinstance(record, Schema):
                out.schemas[record.id] = record
            elif isinstance(record, Channel):
                out.channels[record.id] = record
            elif isinstance(record, Statistics):
                out.statistics = record
            elif isinstance(record, AttachmentIndex):
                out.attachment_indexes.append(record)
            else:
                out.metadata_indexes.append(record)
        pos = end
    out.chunks = _chunk_table(np.frombuffer(buf, np.uint8), np.array(chunk_at, np.int64), path)
    return out


def _chunk_table(buf: np.ndarray, at: np.ndarray, path: Path) -> ChunkTable:
    """Parses the chunk index records starting at `at` in `buf` (their bounds checked)."""
    if len(at) == 0:
        return ChunkTable()
    body = at + _HEAD.size
    end = body + _get(buf, at + 1, "<i8")

    def get(offset: np.ndarray, dtype: str) -> np.ndarray:
        if (offset + np.dtype(dtype).itemsize > end).any() or (offset < body).any():
            raise CorruptEpisodeError(f"{path}: damaged chunk index in the summary")
        return _get(buf, offset, dtype)

    chunk_start = get(body + 16, "<i8")
    chunk_length = get(body + 24, "<i8")
    map_bytes = get(body + _MAP_AT, "<u4").astype(np.int64)
    if (map_bytes % 10).any():
        raise CorruptEpisodeError(f"{path}: damaged chunk index in the summary")
    after_map = body + _MAP_AT + 4 + map_bytes
    message_index_length = get(after_map, "<i8")
    compression = get(after_map + 8, "<u4").astype(np.int64)
    get(after_map + 12 + compression + 8, "<u8")  # uncompressed size: the record is whole
    if (chunk_start < 0).any() or (chunk_length < 0).any() or (message_index_length < 0).any():
        raise CorruptEpisodeError(f"{path}: damaged chunk index in the summary")
    entries = map_bytes // 10  # (channel u16, offset u64) each
    first = np.cumsum(entries) - entries
    k = np.arange(int(entries.sum()))
    entry_at = np.repeat(body + _MAP_AT + 4, entries) + 10 * (k - np.repeat(first, entries))
    return ChunkTable(
        chunk_start_offsets=chunk_start,
        chunk_lengths=chunk_length,
        message_index_lengths=message_index_length,
        map_chunks=np.repeat(np.arange(len(at), dtype=np.int64), entries),
        map_channels=_get(buf, entry_at, "<u2").astype(np.int64),
        map_offsets=_get(buf, entry_at + 2, "<i8"),
    )


def _get(buf: np.ndarray, offset: np.ndarray, dtype: str) -> np.ndarray:
    """(N,) values of `dtype` at byte offsets `offset` of `buf` (as int64 where integer)."""
    n = np.dtype(dtype).itemsize
    raw = buf[offset[:, None] + np.arange(n)]  # (N, n) bytes, a copy
    return raw.view(dtype)[:, 0].astype(np.int64)


def message_index_entries(
    sections: list[bytes], at: list[int], chunk_nos: np.ndarray, channel_id: int, what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One channel's messages from its message index records, sorted by log time (stable).

    Args:
        sections: The message index section (the records after the chunk) of each chunk
            holding the channel.
        at: Where the channel's record starts in each section.
        chunk_nos: (C,) the chunks' numbers.
        channel_id: The channel.
        what: Names the file and topic in errors.

    Returns:
        (M,) int64 log times, chunk numbers and offsets of the messages in their chunks.

    Raises:
        CorruptEpisodeError: A record is not this channel's message index, or is cut short.
    """
    sizes = [len(sec) for sec in sections]
    bad = [not 0 <= a <= n - _INDEX_HEAD.size for a, n in zip(at, sizes, strict=True)]
    if not any(bad):
        heads = b"".join([sec[a : a + _INDEX_HEAD.size] for sec, a in zip(sections, at, strict=True)])
        head = np.frombuffer(heads, np.uint8).reshape(-1, _INDEX_HEAD.size)  # (C, 15)
        length = head[:, 1:9].copy().view("<i8")[:, 0]  # a damaged huge one is negative
        channel = head[:, 9:11].copy().view("<u2")[:, 0]
        nbytes = head[:, 11:15].copy().view("<u4")[:, 0].astype(np.int64)
        bad = (head[:, 0] != _OP_MESSAGE_INDEX) | (channel != channel_id) | (nbytes % 16 != 0)
        bad |= (length < 6 + nbytes) | (np.array(at) + 9 + length > np.array(sizes))
    if np.any(bad):
        raise CorruptEpisodeError(f"{what}: damaged message index in chunk {int(chunk_nos[int(np.argmax(bad))])}")
    first = [a + _INDEX_HEAD.size for a in at]
    entries = b"".join([sec[a : a + n] for sec, a, n in zip(sections, first, nbytes.tolist(), strict=True)])
    pairs = np.frombuffer(entries, "<u8").reshape(-1, 2)  # (M, 2) log time, offset in the chunk
    times, pos = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    chunks = np.repeat(chunk_nos, nbytes // 16)
    if len(times) > 1 and (np.diff(times) < 0).any():
        order = np.argsort(times, kind="stable")
        times, chunks, pos = times[order], chunks[order], pos[order]
    return times, chunks, pos
