"""Low-level MCAP record parsing, tolerant of files cut short (recorder killed).

`scan()` walks the data section record by record and yields what a rebuilt file needs:
schemas, channels, messages (inside or outside chunks), metadata and attachments. It stops at
the DataEnd record of a complete file, or at the first record that is cut off or fails its
checks in an incomplete one; the `ScanReport` says which and where. A chunk whose CRC does
not match is dropped whole (its messages cannot be trusted) and scanning resumes after it. A
chunk cut off mid-write is decompressed as far as the bytes on disk allow and its complete
records are kept (`salvage_partial`), which is exact after a SIGKILL: the kernel holds a
prefix of what the process wrote.

Records are the `mcap` library's own types (`mcap.records`), parsed from each body by their
`read` methods over a stream that refuses short reads; only the framing (opcode, length),
which a cut-off file breaks, is walked here. Layouts: the MCAP specification
(https://mcap.dev/spec).
"""

from __future__ import annotations

import io
import os
import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Final

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema

from fsm_bag.errors import BagError

MAGIC: Final = b'\x89MCAP0\r\n'
_FOOTER_LEN: Final = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
#: Records larger than this are taken as corruption, not data.
MAX_RECORD: Final = 1 << 32

_U32: Final = struct.Struct('<I')
_U64: Final = struct.Struct('<Q')
_MSG_HEAD: Final = struct.Struct('<HIQQ')
_CHUNK_HEAD: Final = struct.Struct('<QQQI')


Op = Opcode
Record = Schema | Channel | Message | Metadata | Attachment


@dataclass
class ScanReport:
    """What `scan()` found; filled in while iterating."""

    path: Path
    size: int = 0
    profile: str = ''
    library: str = ''
    complete: bool = False
    good_bytes: int = 0
    problem: str = ''
    chunks: int = 0
    chunk_compressions: set[str] = field(default_factory=set)
    dropped_chunks: int = 0
    salvaged_definitions: int = 0
    partial_chunk_messages: int = 0
    lost_bytes: int = 0


class ShortRecordError(Exception):
    """A record body ends before its fields do."""


class _Exact(io.BytesIO):
    """A record body that refuses short reads (mcap's reader would return what is left)."""

    def read(self, n: int | None = -1) -> bytes:
        data = super().read(n)
        if n is not None and n >= 0 and len(data) != n:
            raise ShortRecordError
        return data


def _parse(body: bytes | memoryview, kind: Any, *args: int) -> Any:
    """One record of mcap type `kind` from its body, which it must fill exactly."""
    view = bytes(body)
    stream = ReadDataStream(_Exact(view))
    try:
        record = kind.read(stream, *args)
    except (EndOfFile, struct.error) as exc:
        raise ShortRecordError from exc
    if stream.count != len(view):
        raise ShortRecordError
    return record


def parse_header(body: bytes) -> tuple[str, str]:
    header = _parse(body, Header)
    return str(header.profile), str(header.library)


def parse_message(body: bytes | memoryview) -> Message:
    if len(body) < _MSG_HEAD.size:
        raise ShortRecordError
    return _parse(body, Message, len(body))  # type: ignore[no-any-return]


def parse_chunk(body: bytes | memoryview) -> Chunk:
    """A complete Chunk record (compression, sizes, CRC, compressed records)."""
    return _parse(body, Chunk)  # type: ignore[no-any-return]


_PARSERS: Final[dict[int, Any]] = {
    Op.SCHEMA: Schema,
    Op.CHANNEL: Channel,
    Op.METADATA: Metadata,
    Op.ATTACHMENT: Attachment,
}


def sniff(path: Path) -> str:
    """'' if `path` starts like an MCAP file, else why it is not one (for error messages)."""
    try:
        with open(path, 'rb') as handle:
            head = handle.read(16)
    except OSError as exc:
        return f'cannot be read ({exc.strerror or exc})'
    if not head:
        return 'is empty (0 bytes)'
    if head.startswith(MAGIC):
        return ''
    if head.startswith(b'#ROSBAG V'):
        return 'is a ROS 1 bag; only ROS 2 (rosbag2) MCAP bags are supported'
    if head.startswith(b'SQLite format 3\x00'):
        return 'is a SQLite3 (.db3) bag; only the mcap storage is supported'
    if len(head) < len(MAGIC) and MAGIC.startswith(head):
        return f'is truncated ({len(head)} bytes, not even an MCAP header)'
    return 'is not an MCAP file (bad magic)'


def footer_ok(path: Path) -> bool:
    """True if the file ends with a Footer record and the closing magic."""
    try:
        size = path.stat().st_size
        if size < 2 * len(MAGIC) + _FOOTER_LEN:
            return False
        with open(path, 'rb') as handle:
            handle.seek(size - _FOOTER_LEN - len(MAGIC))
            tail = handle.read(_FOOTER_LEN + len(MAGIC))
    except OSError:
        return False
    return tail.endswith(MAGIC) and tail[0] == Op.FOOTER and _U64.unpack_from(tail, 1)[0] == 20


def decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame

        out: bytes = lz4.frame.decompress(data)
        return out
    msg = f'unsupported chunk compression {compression!r}'
    raise BagError(msg)


def _decompress_prefix(compression: str, data: bytes) -> bytes:
    """As much of a cut-off compressed chunk as can be decoded."""
    try:
        if compression == '':
            return data
        if compression == 'zstd':
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        if compression == 'lz4':
            import lz4.frame

            out: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data)
            return out
    except Exception:  # any decoder failure: nothing usable
        return b''
    return b''


def chunk_records(raw: bytes | memoryview, *, partial: bool) -> Iterator[Record]:
    """Records inside a chunk; with `partial`, stop quietly at the first incomplete one."""
    pos = 0
    end = len(raw)
    view = memoryview(raw)
    while pos < end:
        if end - pos < 9:
            if partial:
                return
            msg = 'chunk ends inside a record header'
            raise BagError(msg)
        opcode = raw[pos]
        (length,) = _U64.unpack_from(view, pos + 1)
        body_start = pos + 9
        body_end = body_start + length
        if body_end > end:
            if partial:
                return
            msg = 'chunk record runs past the chunk end'
            raise BagError(msg)
        body = view[body_start:body_end]
        try:
            if opcode == Op.MESSAGE:
                yield parse_message(body)
            elif opcode in (Op.SCHEMA, Op.CHANNEL):
                yield _parse(body, _PARSERS[opcode])
            elif opcode == 0:
                if partial:
                    return
                msg = f'invalid record opcode {opcode} inside a chunk'
                raise BagError(msg)
        except (ShortRecordError, UnicodeDecodeError) as exc:
            if partial:
                return
            msg = 'malformed record inside a chunk'
            raise BagError(msg) from exc
        pos = body_end


def _parse_chunk_prefix(body: bytes) -> tuple[str, bytes] | None:
    """Compression and available record bytes of a chunk whose body was cut off."""
    start = _CHUNK_HEAD.size
    if len(body) < start + 4:
        return None
    (length,) = _U32.unpack_from(body, start)
    data_at = start + 4 + length + 8  # compression string, then the records' u64 length
    if len(body) < data_at:
        return None
    try:
        compression = bytes(body[start + 4 : start + 4 + length]).decode('utf-8')
    except UnicodeDecodeError:
        return None
    return compression, bytes(body[data_at:])


def scan(path: Path, report: ScanReport, *, salvage_partial: bool = True) -> Iterator[Record]:
    """Yield the data records of an MCAP file, complete or cut short, in file order."""
    reason = sniff(path)
    if reason:
        msg = f'{path} {reason}'
        raise BagError(msg)
    report.size = path.stat().st_size
    with open(path, 'rb') as handle:
        handle.read(len(MAGIC))
        report.good_bytes = len(MAGIC)
        yield from _scan_records(handle, report, salvage_partial=salvage_partial)
    report.lost_bytes = max(0, report.size - report.good_bytes) if not report.complete else 0


def _scan_records(
    handle: BinaryIO, report: ScanReport, *, salvage_partial: bool
) -> Iterator[Record]:
    size = report.size
    first = True
    while True:
        start = handle.tell()
        head = handle.read(9)
        if not head:
            report.problem = report.problem or 'file ends without DataEnd/Footer'
            return
        if len(head) < 9:
            report.problem = f'cut off inside a record header at byte {start}'
            return
        opcode = head[0]
        (length,) = _U64.unpack_from(head, 1)
        if first and opcode != Op.HEADER:
            report.problem = 'first record is not an MCAP Header'
            return
        if length > MAX_RECORD:
            report.problem = f'implausible record length {length} at byte {start}'
            return
        available = size - start - 9
        if length > available:
            body = handle.read(available)
            if opcode == Op.CHUNK and salvage_partial:
                yield from _salvage(body, report)
            report.problem = f'cut off inside a {_opname(opcode)} record at byte {start}'
            return
        body = handle.read(length)
        try:
            if opcode == Op.HEADER:
                if not first:
                    report.problem = f'second Header record at byte {start}'
                    return
                report.profile, report.library = parse_header(body)
            elif opcode == Op.DATA_END or opcode == Op.FOOTER:
                report.complete = True
                report.good_bytes = start + 9 + length
                return
            elif opcode == Op.CHUNK:
                yield from _chunk(body, report)
            elif opcode == Op.MESSAGE:
                yield parse_message(body)
            elif opcode in _PARSERS:
                yield _parse(body, _PARSERS[opcode])
            elif opcode == 0:
                report.problem = f'invalid record (opcode 0) at byte {start}'
                return
        except (ShortRecordError, UnicodeDecodeError):
            report.problem = f'malformed {_opname(opcode)} record at byte {start}'
            return
        first = False
        report.good_bytes = start + 9 + length


def _chunk(body: bytes, report: ScanReport) -> Iterator[Record]:
    chunk = parse_chunk(body)
    compression, usize, crc = chunk.compression, chunk.uncompressed_size, chunk.uncompressed_crc
    data = chunk.data
    report.chunks += 1
    report.chunk_compressions.add(compression or 'none')
    try:
        raw = decompress(compression, data, usize)
    except Exception:  # unknown compression or a corrupt compressed stream
        report.dropped_chunks += 1
        return
    if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
        # Its messages cannot be trusted, but the schemas and channels it defines (the first
        # chunk of a file holds them all) are kept if they parse cleanly, so that the rest of
        # the file does not lose its channels.
        report.dropped_chunks += 1
        for record in chunk_records(raw, partial=True):
            if isinstance(record, Schema | Channel) and _plausible(record):
                report.salvaged_definitions += 1
                yield record
        return
    try:
        records = list(chunk_records(raw, partial=False))
    except BagError:
        report.dropped_chunks += 1
        return
    yield from records


_TYPE_NAME: Final = re.compile(r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z0-9_]+)*$')
_TOPIC_NAME: Final = re.compile(r'^/[A-Za-z0-9_~{}/]*$')


def _plausible(record: Schema | Channel) -> bool:
    """A definition record from a corrupt chunk that still looks exactly like one."""
    if isinstance(record, Schema):
        try:
            record.data.decode('utf-8')
        except UnicodeDecodeError:
            return False
        return bool(_TYPE_NAME.match(record.name)) and record.encoding.isprintable()
    return (
        bool(_TOPIC_NAME.match(record.topic))
        and record.message_encoding.isprintable()
        and all(k.isprintable() for k in record.metadata)
    )


def _salvage(body: bytes, report: ScanReport) -> Iterator[Record]:
    parsed = _parse_chunk_prefix(body)
    if parsed is None:
        return
    compression, data = parsed
    if compression not in ('', 'zstd', 'lz4'):
        return
    raw = _decompress_prefix(compression, data)
    for record in chunk_records(raw, partial=True):
        if isinstance(record, Message):
            report.partial_chunk_messages += 1
        yield record


def _opname(opcode: int) -> str:
    try:
        return Op(opcode).name.lower().replace('_', ' ')
    except ValueError:
        return f'opcode-0x{opcode:02x}'


def peek_chunk_compression(path: Path) -> str | None:
    """Compression of the first chunk ('' = none), reading record headers only."""
    try:
        size = os.stat(path).st_size
        with open(path, 'rb') as handle:
            if handle.read(len(MAGIC)) != MAGIC:
                return None
            while True:
                start = handle.tell()
                head = handle.read(9)
                if len(head) < 9:
                    return None
                (length,) = _U64.unpack_from(head, 1)
                if head[0] == Op.CHUNK:
                    body = handle.read(min(length, _CHUNK_HEAD.size + 4 + 64))
                    prefix = _parse_chunk_prefix(body + bytes(8))
                    return None if prefix is None else prefix[0]
                if head[0] in (Op.DATA_END, Op.FOOTER) or start + 9 + length > size:
                    return None
                handle.seek(length, os.SEEK_CUR)
    except (OSError, ShortRecordError, UnicodeDecodeError):
        return None
