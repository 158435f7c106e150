"""What proves an MCAP file is the one that was written: its CRCs.

An MCAP file carries four kinds: the footer's summary CRC (the summary section: channels,
statistics, indexes), the data end's data-section CRC (every byte before it: metadata,
attachments, compressed chunks), each chunk's CRC of its uncompressed records, and each
attachment's CRC. `McapIndex` checks the first two when it opens a file (`verify="full"`,
one sequential read of the compressed file, about 2 GB/s here), which covers every byte it
will read; where the data-section CRC was not written (older training runs), or with
`verify="chunks"` (no whole-file pass), it checks each chunk's CRC as it decompresses it
and each attachment's as it reads it. A damaged file is a `CorruptEpisodeError`, never
numbers. (Episode files are never changed after they are renamed into place, so what was
verified at open stays verified.)
`scan_records` is `rolldeck check`'s record-by-record pass.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Literal

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message
from mcap.stream_reader import StreamReader

from recorder.errors import CorruptEpisodeError

MAGIC = b"\x89MCAP0\r\n"
DECODE_ERRORS: tuple[type[BaseException], ...] = (
    McapError, struct.error, ValueError, EOFError, KeyError, IndexError, zstandard.ZstdError
)  # fmt: skip
"""What a damaged MCAP makes the mcap library (and analysis' readers) raise."""

Verify = Literal["full", "chunks", "none"]
"""How much a reader checks: "full" the summary and data-section CRCs at open (every byte);
"chunks" the summary CRC at open, then each chunk's and attachment's CRC as it is read (no
pass over the whole file; metadata records have no CRC of their own and go unchecked);
"none" nothing (benchmarks' baseline)."""

_OP_DATA_END, _OP_FOOTER = 0x0F, 0x02
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END = struct.Struct("<BQI")  # opcode, length, data_section_crc
_BLOCK = 1 << 20


def _crc_of_range(f: BinaryIO, start: int, stop: int) -> int:
    crc = 0
    f.seek(start)
    remaining = stop - start
    while remaining > 0:
        block = f.read(min(_BLOCK, remaining))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        remaining -= len(block)
    return crc


class BoundedReader:
    """A read-only view of a file whose reads never ask for more than the file holds: a
    damaged length field then gives a short read (an error in the mcap reader) instead of a
    many-gigabyte allocation or an overflow."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self._size = os.fstat(f.fileno()).st_size

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def read(self, n: int | None = -1) -> bytes:
        left = max(0, self._size - self._f.tell())
        return self._f.read(left if n is None or n < 0 else min(n, left))


def verify_file_crcs(f: BinaryIO, size: int, path: Path, *, data_section: bool) -> bool:
    """Checks the footer's summary CRC and (if `data_section`) the data end's CRC; returns
    True if the data section was verified (then every chunk's compressed bytes are too).

    A CRC of zero means "not written" and is skipped, as the MCAP spec says.

    Raises:
        CorruptEpisodeError: A CRC does not match, or the footer or data end is not where the
            file's layout puts it.
    """
    footer_at = size - len(MAGIC) - _FOOTER.size
    f.seek(footer_at)
    raw = f.read(_FOOTER.size)
    if len(raw) != _FOOTER.size:
        raise CorruptEpisodeError(f"{path}: truncated MCAP (no footer)")
    op, length, summary_start, _, summary_crc = _FOOTER.unpack(raw)
    if op != _OP_FOOTER or length != _FOOTER.size - 9 or not 0 <= summary_start <= footer_at:
        raise CorruptEpisodeError(f"{path}: damaged MCAP footer")
    if summary_start and summary_crc and _crc_of_range(f, summary_start, footer_at + _FOOTER.size - 4) != summary_crc:
        raise CorruptEpisodeError(f"{path}: summary CRC mismatch (damaged counts, channels or indexes)")
    if not data_section:
        return False
    data_end_at = (summary_start or footer_at) - _DATA_END.size
    f.seek(data_end_at)
    raw = f.read(_DATA_END.size)
    if data_end_at < len(MAGIC) or len(raw) != _DATA_END.size:
        raise CorruptEpisodeError(f"{path}: no data end record where the footer says the data section ends")
    op, length, data_crc = _DATA_END.unpack(raw)
    if op != _OP_DATA_END or length != 4:
        raise CorruptEpisodeError(f"{path}: no data end record where the footer says the data section ends")
    if data_crc and _crc_of_range(f, 0, data_end_at) != data_crc:
        raise CorruptEpisodeError(f"{path}: data section CRC mismatch (damaged metadata, attachments or chunks)")
    return bool(data_crc)


def decompress(chunk: Chunk, path: Path, *, validate_crc: bool) -> bytes:
    """Returns a chunk's records, checking its CRC if asked."""
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        except zstandard.ZstdError as err:
            raise CorruptEpisodeError(f"{path}: chunk does not decompress ({err})") from err
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise CorruptEpisodeError(f"{path}: unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise CorruptEpisodeError(f"{path}: chunk decompresses to {len(data)} bytes, its header says "
                                  f"{chunk.uncompressed_size}")  # fmt: skip
    if validate_crc and chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CorruptEpisodeError(f"{path}: chunk CRC mismatch (damaged data)")
    return data


def attachment_crc_ok(record_body: bytes) -> bool:
    """True if an attachment record's body (after opcode and length) matches its CRC (0: none)."""
    (crc,) = struct.unpack_from("<I", record_body, len(record_body) - 4)
    return crc == 0 or zlib.crc32(record_body[:-4]) == crc


@dataclass
class RecordScan:
    """What reading every record of a file once found.

    Attributes:
        channels: Channel id -> topic.
        message_counts: Channel id -> number of messages.
        backwards: In file order, the topic of every message logged earlier than the
            previous one of its channel (None if its channel was not seen yet).
        data_section_crc: The data end's data-section CRC (0: not written; None: no data end).
        has_footer: True if the file has a footer record.
    """

    channels: dict[int, str] = field(default_factory=dict)
    message_counts: dict[int, int] = field(default_factory=dict)
    backwards: list[str | None] = field(default_factory=list)
    data_section_crc: int | None = None
    has_footer: bool = False


def scan_records(path: Path) -> RecordScan:
    """Reads every record of an MCAP file once, validating chunk and data-section CRCs.

    Raises:
        OSError: The file cannot be read.
        One of `DECODE_ERRORS`: A record is damaged or the file is truncated.
    """
    scan = RecordScan()
    last_time: dict[int, int] = {}
    with open(path, "rb") as f:
        for record in StreamReader(BoundedReader(f), validate_crcs=True).records:  # type: ignore[arg-type]
            if isinstance(record, Channel):
                scan.channels[record.id] = record.topic
            elif isinstance(record, Message):
                cid = record.channel_id
                scan.message_counts[cid] = scan.message_counts.get(cid, 0) + 1
                if record.log_time < last_time.get(cid, -1):
                    scan.backwards.append(scan.channels.get(cid))
                last_time[cid] = record.log_time
            elif isinstance(record, DataEnd):
                scan.data_section_crc = record.data_section_crc
            elif isinstance(record, Footer):
                scan.has_footer = True
    return scan
