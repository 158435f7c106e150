"""Random access to one MCAP file's messages through its chunk and message indexes.

`McapIndex` reads the summary (metadata, attachments, channels, chunk indexes; parsed
into arrays by `analysis.mcap_summary`) at open and, when a channel is first read, its
message index from the chunks that hold it: one read of the message index section after
each such chunk (a few bytes per message, never message data), kept for the next
channel until every channel is indexed. A message is then one chunk decompression away
(the last few chunks are cached). A file without a summary (an episode killed mid-write) is *recovered* instead:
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
from collections.abc import Iterator, Sequence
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
from analysis.mcap_summary import ChunkTable, message_index_entries, read_summary
from recorder.errors import CorruptEpisodeError, NotAnEpisodeError

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_METADATA = 0x03, 0x04, 0x05, 0x0C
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
        self._summary: Summary | None = None
        self._chunks = ChunkTable()
        self.metadata: dict[str, dict[str, str]] = {}
        self.schemas: dict[int, str] = {}
        self.channels: dict[str, tuple[int, str]] = {}
        self.message_counts: dict[str, int] = {}
        self.start_time = self.end_time = 0
        self._attachments: dict[str, tuple[int, int]] = {}  # name -> record offset, length
        self._mem_attachments: dict[str, bytes] = {}
        self._mem_chunks: list[bytes] = []
        self._cache: OrderedDict[int, bytes] = OrderedDict()
        self._index: dict[str, ChannelIndex] = {}  # built per channel on first use
        self._by_id: dict[int, str] = {}
        self._section_cache: dict[int, bytes] = {}  # chunk -> its message index records
        self._size = 0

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
            index._size = size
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
        section = read_summary(self._f, self._size, self.path)
        self._chunks = section.chunks
        for mi in section.metadata_indexes:
            record = self._record(mi.offset, mi.length, _OP_METADATA, f"metadata {mi.name!r}")
            metadata = Metadata.read(ReadDataStream(io.BytesIO(record)))
            self.metadata[metadata.name] = dict(metadata.metadata)
        self._attachments = {a.name: (a.offset, a.length) for a in section.attachment_indexes}
        self.schemas = {sid: s.name for sid, s in section.schemas.items()}
        for ch in section.channels.values():
            self._add_channel(ch)
        stats = section.statistics
        if stats is not None:
            for cid, count in stats.channel_message_counts.items():
                self.message_counts[section.channels[cid].topic] = count
            self.start_time, self.end_time = stats.message_start_time, stats.message_end_time
        else:  # no counts in the summary: count from the message indexes
            for topic in self.channels:
                self.message_counts[topic] = len(self.channel_index(topic).times)

    def _record(self, offset: int, length: int, opcode: int, what: str) -> bytes:
        """The body of the record at `offset` (`length` bytes with opcode and length)."""
        if not (0 <= offset and 9 <= length and offset + length <= self._size):
            raise CorruptEpisodeError(f"{self.path}: the summary's index of {what} is wrong")
        self._f.seek(offset)
        raw = self._f.read(length)
        if len(raw) != length or raw[0] != opcode:
            raise CorruptEpisodeError(f"{self.path}: the summary's index of {what} is wrong")
        return raw[9:]

    @property
    def summary(self) -> Summary | None:
        """The summary section as `mcap` reads it (None for a recovered file); read on first
        use, for `rolldeck check` (reading goes through the arrays of `analysis.mcap_summary`)."""
        if self._summary is None and not self.recovered:
            self._f.seek(0)
            self._summary = SeekingReader(self._f).get_summary()
        return self._summary

    def _add_channel(self, ch: Channel) -> None:
        self.channels[ch.topic] = (ch.id, self.schemas.get(ch.schema_id, ""))
        self._by_id[ch.id] = ch.topic
        self.message_counts.setdefault(ch.topic, 0)

    def _recover(self) -> None:
        """Rebuilds everything from the records before the first damaged one."""
        self.recovered, self._summary, self._chunks = True, None, ChunkTable()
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

    def _build_channel(self, topic: str) -> ChannelIndex:
        """Reads one channel's message index records, from the chunks that hold it only."""
        cid, schema_name = self.channels[topic]
        table = self._chunks
        if (table.message_index_lengths == 0).any():
            no = int(np.argmax(table.message_index_lengths == 0))
            raise CorruptEpisodeError(f"{self.path}: chunk {no} has no message index")
        chunk_nos, at = table.of_channel(cid)
        if not len(chunk_nos):
            return ChannelIndex(topic, schema_name)
        sections = self._sections(chunk_nos)
        at = (at - table.chunk_start_offsets[chunk_nos] - table.chunk_lengths[chunk_nos]).tolist()
        times, chunks, pos = message_index_entries(sections, at, chunk_nos, cid, f"{self.path}: {topic}")
        if len(self._index) + 1 >= len(self.channels):
            self._section_cache.clear()  # every channel is indexed: no more reads
        return ChannelIndex(topic, schema_name, times, chunks, pos)

    def _sections(self, chunk_nos: np.ndarray) -> list[bytes]:
        """The message index sections (the records after each chunk) of some chunks, each
        read once and kept until every channel is indexed.

        Raises:
            CorruptEpisodeError: A section lies past the end of the file.
        """
        table, fd, out = self._chunks, self._f.fileno(), []
        for no in chunk_nos.tolist():
            sec = self._section_cache.get(no)
            if sec is None:  # the table's numbers are >= 0; sums in Python ints cannot wrap
                start = int(table.chunk_start_offsets[no]) + int(table.chunk_lengths[no])
                n = int(table.message_index_lengths[no])
                sec = os.pread(fd, n, start) if start + n <= self._size else b""
                if len(sec) != n:
                    raise CorruptEpisodeError(f"{self.path}: message index of chunk {no} is past the end of the file")
                self._section_cache[no] = sec
            out.append(sec)
        return out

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
        """Returns where the messages of `topic` are (empty if the topic is absent).

        The first call for a topic reads its message index (a recovered file's index was
        built whole when it was read).

        Raises:
            CorruptEpisodeError: The topic's message index is damaged.
        """
        idx = self._index.get(topic)
        if idx is not None:
            return idx
        if self.recovered or topic not in self.channels:
            return ChannelIndex(topic, "")
        idx = self._index[topic] = self._build_channel(topic)
        return idx

    # ------------------------------------------------------------------ data

    def message(self, idx: ChannelIndex, k: int) -> tuple[int, bytes]:
        """Returns (log_time, payload) of the k-th message (in time order) of a channel."""
        return self._message_at(int(idx.chunks[k]), int(idx.offsets[k]))

    def _message_at(self, no: int, pos: int) -> tuple[int, bytes]:
        data = self._chunk(no)
        if pos < 0:
            raise CorruptEpisodeError(f"{self.path}: message index points outside its chunk")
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
        for no, pos in zip(idx.chunks.tolist(), idx.offsets.tolist(), strict=True):
            yield self._message_at(no, pos)

    def iter_merged(self, idxs: Sequence[ChannelIndex]) -> Iterator[tuple[int, int, bytes]]:
        """Yields (i, log_time, payload) of every message of the channels `idxs[i]`, merged
        in log time order (ties in file order), as `mcap`'s `iter_messages` does: with chunks
        in time order, each chunk is decompressed once for all the channels.
        """
        if not idxs:
            return
        times = np.concatenate([idx.times for idx in idxs])
        chunks = np.concatenate([idx.chunks for idx in idxs])
        offsets = np.concatenate([idx.offsets for idx in idxs])
        which = np.repeat(np.arange(len(idxs)), [len(idx.times) for idx in idxs])
        order = np.lexsort((offsets, chunks, times))  # by time, then file position
        for i, no, pos in zip(which[order].tolist(), chunks[order].tolist(),
                              offsets[order].tolist(), strict=True):  # fmt: skip
            yield (i, *self._message_at(no, pos))

    def _chunk(self, no: int) -> bytes:
        if self.recovered:
            return self._mem_chunks[no]
        data = self._cache.get(no)
        if data is not None:
            self._cache.move_to_end(no)
            return data
        start, length = int(self._chunks.chunk_start_offsets[no]), int(self._chunks.chunk_lengths[no])
        if length < 9 or start + length > self._size:
            raise CorruptEpisodeError(f"{self.path}: chunk {no} lies past the end of the file")
        self._f.seek(start + 9)
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(self._f.read(length - 9))))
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
        if not (0 <= offset and 13 <= length and offset + length <= self._size):
            raise CorruptEpisodeError(f"{self.path}: attachment index of {name!r} is wrong")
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
        self._section_cache.clear()
        self._f.close()
        self._cache.clear()

    def __enter__(self) -> McapIndex:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
