"""Random access to one MCAP file's messages through its chunk and message indexes.

`McapIndex` reads the summary (metadata, attachments, channels, chunk indexes) at open
and, on first use, the per-chunk message indexes (a few bytes per message, never the
message data). A message is then one chunk decompression away (the last few chunks are
cached). A file without a summary (an episode killed mid-write) is *recovered* instead:
its complete chunks are read once, in memory, and the truncated tail is ignored. What it
reads is verified by its CRCs (`analysis.mcap_integrity`): a damaged file raises
`CorruptEpisodeError` instead of giving numbers.

It is analysis's one MCAP reader: episodes (`analysis.replay`) and training runs
(`analysis.training_runs`) read through it; `rolldeck check` adds a record-by-record scan
(`mcap_integrity.scan_records`).
"""

from __future__ import annotations

import io
import os
import struct
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from analysis.mcap_integrity import (
    DECODE_ERRORS,
    MAGIC,
    BoundedReader,
    Verify,
    attachment_crc_ok,
    decompress,
    verify_file_crcs,
)
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_MESSAGE_INDEX = 0x03, 0x04, 0x05, 0x07
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log_time, publish_time
_CACHE_CHUNKS = 4


@dataclass
class ChannelIndex:
    """Where every message of one channel is, sorted by log time.

    Attributes:
        topic: The channel's topic.
        schema_name: Its schema's name (e.g. "rolldeck.Step").
        times: (M,) int64 log times, ascending.
        chunks: (M,) int64 chunk numbers.
        offsets: (M,) int64 offsets of the message records in the uncompressed chunks.
    """

    topic: str
    schema_name: str
    times: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    chunks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


class McapIndex:
    """One open MCAP file. Use `McapIndex.open`; close with `close()` or `with`.

    Attributes:
        path: The file.
        recovered: True if the file had no usable summary and was rebuilt from its chunks.
        metadata: Metadata records, name -> map.
        schemas: Schema id -> name.
        channels: Topic -> (channel id, schema name).
        message_counts: Topic -> number of messages.
        start_time: Smallest log time (0 without messages).
        end_time: Largest log time (0 without messages).
    """

    def __init__(self, path: Path, stream: io.BufferedReader, *, verify: Verify = "full") -> None:
        self.path = path
        self.verify = verify
        self._check_chunks = verify != "none"  # off once the data-section CRC covered them
        self._f = stream
        self.recovered = False
        self.summary: Summary | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.schemas: dict[int, str] = {}
        self.channels: dict[str, tuple[int, str]] = {}
        self.message_counts: dict[str, int] = {}
        self.start_time = self.end_time = 0
        self._attachments: dict[str, tuple[int, int]] = {}  # name -> record offset, length
        self._mem_attachments: dict[str, bytes] = {}
        self._mem_chunks: list[bytes] = []
        self._cache: OrderedDict[int, bytes] = OrderedDict()
        self._index: dict[str, ChannelIndex] | None = None
        self._by_id: dict[int, str] = {}

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        *,
        allow_recovery: bool = False,
        verify: Verify = "full",
    ) -> McapIndex:
        """Opens an MCAP file, reading only its summary section.

        Args:
            path: The file.
            allow_recovery: If the summary is missing or unreadable, rebuild the index from
                the complete chunks instead of failing (for `.partial` episodes).
            verify: Which CRCs to check (`mcap_integrity.Verify`): by default the summary and
                data-section CRCs now and every chunk's CRC when it is decompressed.

        Raises:
            NotAnEpisodeError: Empty, or not an MCAP file.
            CorruptEpisodeError: Truncated or damaged (and recovery not allowed or impossible).
            OSError: The file cannot be opened.
        """
        path = Path(path)
        f = open(path, "rb")  # noqa: SIM115 (owned by the index)
        try:
            size = os.fstat(f.fileno()).st_size
            if size == 0:
                raise NotAnEpisodeError(f"{path}: empty file, not an MCAP episode")
            if f.read(len(MAGIC)) != MAGIC:
                raise NotAnEpisodeError(f"{path}: not an MCAP file (bad magic bytes)")
            index = cls(path, f, verify=verify)
            try:
                f.seek(size - len(MAGIC))
                if f.read(len(MAGIC)) != MAGIC:
                    raise CorruptEpisodeError(f"{path}: truncated MCAP (no closing magic)")
                if verify != "none":
                    index._check_chunks = not verify_file_crcs(f, size, path, data_section=verify == "full")
                index._load_summary()
            except (CorruptEpisodeError, *DECODE_ERRORS) as err:
                if not allow_recovery:
                    if isinstance(err, CorruptEpisodeError):
                        raise
                    raise CorruptEpisodeError(f"{path}: truncated or damaged MCAP ({err})") from err
                index._recover()
            return index
        except BaseException:
            f.close()
            raise

    def _load_summary(self) -> None:
        self._f.seek(0)
        reader = SeekingReader(self._f)
        summary = reader.get_summary()
        if summary is None:
            raise CorruptEpisodeError(f"{self.path}: MCAP without a summary section")
        self.summary = summary
        self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        self._attachments = {a.name: (a.offset, a.length) for a in summary.attachment_indexes}
        self.schemas = {sid: s.name for sid, s in summary.schemas.items()}
        for ch in summary.channels.values():
            self._add_channel(ch)
        stats = summary.statistics
        if stats is not None:
            for cid, count in stats.channel_message_counts.items():
                self.message_counts[summary.channels[cid].topic] = count
            self.start_time, self.end_time = stats.message_start_time, stats.message_end_time
        else:
            self._build_index()

    def _add_channel(self, ch: Channel) -> None:
        self.channels[ch.topic] = (ch.id, self.schemas.get(ch.schema_id, ""))
        self._by_id[ch.id] = ch.topic
        self.message_counts.setdefault(ch.topic, 0)

    def _recover(self) -> None:
        """Rebuilds everything from the records before the first damaged one."""
        self.recovered, self.summary = True, None
        self.metadata, self.channels, self._by_id, self.message_counts = {}, {}, {}, {}
        self._f.seek(0)
        entries: dict[int, list[tuple[int, int, int]]] = {}
        try:
            for record in StreamReader(BoundedReader(self._f), emit_chunks=True).records:  # type: ignore[arg-type]
                if isinstance(record, Schema):
                    self.schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    self._add_channel(record)
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    self._mem_attachments[record.name] = record.data
                elif isinstance(record, Chunk):
                    data = decompress(record, self.path, validate_crc=True)
                    self._walk_chunk(data, len(self._mem_chunks), entries)
                    self._mem_chunks.append(data)
        except DECODE_ERRORS:
            pass  # the truncated tail: keep what was complete
        self._index = self._finish_index(entries)

    def _walk_chunk(
        self, data: bytes, no: int, entries: dict[int, list[tuple[int, int, int]]]
    ) -> None:
        pos = 0
        while pos + 9 <= len(data):
            op, length = data[pos], _U64.unpack_from(data, pos + 1)[0]
            body = data[pos + 9 : pos + 9 + length]
            if op == _OP_MESSAGE:
                _, _, cid, _, log_time, _ = _MSG_HEAD.unpack_from(data, pos)
                entries.setdefault(cid, []).append((log_time, no, pos))
            elif op == _OP_SCHEMA:
                schema = Schema.read(ReadDataStream(io.BytesIO(body)))
                self.schemas[schema.id] = schema.name
            elif op == _OP_CHANNEL:
                self._add_channel(Channel.read(ReadDataStream(io.BytesIO(body))))
            pos += 9 + length

    # ------------------------------------------------------------------ index

    def _build_index(self) -> None:
        assert self.summary is not None  # only called for indexed files
        entries: dict[int, list[np.ndarray]] = {}
        for no, ci in enumerate(self.summary.chunk_indexes):
            if not ci.message_index_length:
                raise CorruptEpisodeError(f"{self.path}: chunk {no} has no message index")
            self._f.seek(ci.chunk_start_offset + ci.chunk_length)
            buf = self._f.read(ci.message_index_length)
            pos = 0
            while pos + 9 <= len(buf):
                op, length = buf[pos], _U64.unpack_from(buf, pos + 1)[0]
                if op == _OP_MESSAGE_INDEX:
                    cid, nbytes = struct.unpack_from("<HI", buf, pos + 9)
                    pairs = np.frombuffer(buf, "<u8", nbytes // 8, pos + 15).reshape(-1, 2)
                    rows = np.empty((len(pairs), 3), np.int64)
                    rows[:, 0], rows[:, 1], rows[:, 2] = pairs[:, 0], no, pairs[:, 1]
                    entries.setdefault(cid, []).append(rows)
                pos += 9 + length
        self._index = self._finish_index(
            {cid: np.concatenate(parts) for cid, parts in entries.items()}
        )

    def _finish_index(self, entries: dict[int, object]) -> dict[str, ChannelIndex]:
        out = {
            topic: ChannelIndex(topic, schema_name)
            for topic, (_, schema_name) in self.channels.items()
        }
        times: list[int] = []
        for cid, rows in entries.items():
            arr = np.asarray(rows, np.int64).reshape(-1, 3)
            arr = arr[np.argsort(arr[:, 0], kind="stable")]
            topic = self._by_id.get(cid)
            if topic is None:
                raise CorruptEpisodeError(f"{self.path}: messages on unknown channel {cid}")
            out[topic].times, out[topic].chunks, out[topic].offsets = arr[:, 0], arr[:, 1], arr[:, 2]
            if self.recovered:
                self.message_counts[topic] = len(arr)
            if len(arr):
                times += [int(arr[0, 0]), int(arr[-1, 0])]
        if self.recovered and times:
            self.start_time, self.end_time = min(times), max(times)
        return out

    def channel_index(self, topic: str) -> ChannelIndex:
        """Returns where the messages of `topic` are (empty if the topic is absent)."""
        if self._index is None:
            self._build_index()
        assert self._index is not None
        return self._index.get(topic) or ChannelIndex(topic, "")

    # ------------------------------------------------------------------ data

    def message(self, idx: ChannelIndex, k: int) -> tuple[int, bytes]:
        """Returns (log_time, payload) of the k-th message (in time order) of a channel."""
        data = self._chunk(int(idx.chunks[k]))
        pos = int(idx.offsets[k])
        try:
            op, length, _, _, log_time, _ = _MSG_HEAD.unpack_from(data, pos)
        except struct.error as err:
            raise CorruptEpisodeError(
                f"{self.path}: message index points outside its chunk"
            ) from err
        if op != _OP_MESSAGE:
            raise CorruptEpisodeError(f"{self.path}: message index points at a non-message record")
        return log_time, data[pos + 31 : pos + 9 + length]

    def iter_messages(self, idx: ChannelIndex) -> Iterator[tuple[int, bytes]]:
        """Yields (log_time, payload) of every message of a channel in time order."""
        for k in range(len(idx.times)):
            yield self.message(idx, k)

    def _chunk(self, no: int) -> bytes:
        if self.recovered:
            return self._mem_chunks[no]
        data = self._cache.get(no)
        if data is not None:
            self._cache.move_to_end(no)
            return data
        assert self.summary is not None
        ci = self.summary.chunk_indexes[no]
        self._f.seek(ci.chunk_start_offset + 9)
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(self._f.read(ci.chunk_length - 9))))
        except DECODE_ERRORS as err:
            raise CorruptEpisodeError(f"{self.path}: unreadable chunk {no} ({err})") from err
        data = decompress(chunk, self.path, validate_crc=self._check_chunks)
        self._cache[no] = data
        if len(self._cache) > _CACHE_CHUNKS:
            self._cache.popitem(last=False)
        return data

    def attachment_names(self) -> list[str]:
        """Names of every attachment."""
        return sorted(self._mem_attachments if self.recovered else self._attachments)

    def attachment(self, name: str) -> bytes:
        """Returns one attachment's data (reads only that record).

        Raises:
            KeyError: No attachment has that name.
        """
        if self.recovered:
            return self._mem_attachments[name]
        offset, length = self._attachments[name]
        self._f.seek(offset)
        raw = self._f.read(length)
        if len(raw) != length or length < 9 + 4 or raw[0] != 0x09:
            raise CorruptEpisodeError(f"{self.path}: attachment index of {name!r} is wrong")
        if self._check_chunks and not attachment_crc_ok(raw[9:]):
            raise CorruptEpisodeError(f"{self.path}: attachment {name!r} CRC mismatch (damaged data)")
        try:
            return Attachment.read(ReadDataStream(io.BytesIO(raw[9:]))).data
        except DECODE_ERRORS as err:
            raise CorruptEpisodeError(f"{self.path}: unreadable attachment {name!r} ({err})") from err

    def close(self) -> None:
        """Closes the file (safe to call twice)."""
        self._f.close()
        self._cache.clear()

    def __enter__(self) -> McapIndex:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
