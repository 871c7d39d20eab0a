"""Low-level MCAP record parsing, tolerant of files cut short (recorder killed).

`scan()` walks the data section record by record and yields what a rebuilt file needs:
schemas, channels, messages (inside or outside chunks), metadata and attachments. It stops at
the DataEnd record of a complete file, or at the first record that is cut off or fails its
checks in an incomplete one; the `ScanReport` says which and where. A chunk whose CRC does
not match is dropped whole (its messages cannot be trusted) and scanning resumes after it. A
chunk cut off mid-write is decompressed as far as the bytes on disk allow and its complete
records are kept (`salvage_partial`), which is exact after a SIGKILL: the kernel holds a
prefix of what the process wrote.

Record layouts follow the MCAP specification (https://mcap.dev/spec).
"""

from __future__ import annotations

import enum
import os
import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Final

import zstandard

from fsm_analysis.errors import BagError

MAGIC: Final = b'\x89MCAP0\r\n'
_FOOTER_LEN: Final = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
#: Records larger than this are taken as corruption, not data.
MAX_RECORD: Final = 1 << 32

_U16: Final = struct.Struct('<H')
_U32: Final = struct.Struct('<I')
_U64: Final = struct.Struct('<Q')
_MSG_HEAD: Final = struct.Struct('<HIQQ')
_CHUNK_HEAD: Final = struct.Struct('<QQQI')


class Op(enum.IntEnum):
    """MCAP record opcodes."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


@dataclass(frozen=True, slots=True)
class SchemaRec:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class ChannelRec:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True, slots=True)
class MessageRec:
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True, slots=True)
class MetadataRec:
    name: str
    metadata: dict[str, str]


@dataclass(frozen=True, slots=True)
class AttachmentRec:
    log_time: int
    create_time: int
    name: str
    media_type: str
    data: bytes


Record = SchemaRec | ChannelRec | MessageRec | MetadataRec | AttachmentRec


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


class _Cursor:
    """Bounds-checked reads from a record body."""

    __slots__ = ('buf', 'pos')

    def __init__(self, buf: bytes | memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def take(self, n: int) -> bytes:
        end = self.pos + n
        if n < 0 or end > len(self.buf):
            raise _ShortRecordError
        out = bytes(self.buf[self.pos : end])
        self.pos = end
        return out

    def u16(self) -> int:
        (v,) = _U16.unpack(self.take(2))
        return int(v)

    def u32(self) -> int:
        (v,) = _U32.unpack(self.take(4))
        return int(v)

    def u64(self) -> int:
        (v,) = _U64.unpack(self.take(8))
        return int(v)

    def string(self) -> str:
        return self.take(self.u32()).decode('utf-8')

    def string_map(self) -> dict[str, str]:
        inner = _Cursor(self.take(self.u32()))
        out: dict[str, str] = {}
        while inner.pos < len(inner.buf):
            key = inner.string()
            out[key] = inner.string()
        return out


class _ShortRecordError(Exception):
    """A record body ends before its fields do."""


def parse_header(body: bytes) -> tuple[str, str]:
    cur = _Cursor(body)
    return cur.string(), cur.string()


def parse_schema(body: bytes | memoryview) -> SchemaRec:
    cur = _Cursor(body)
    sid = cur.u16()
    name = cur.string()
    encoding = cur.string()
    return SchemaRec(sid, name, encoding, cur.take(cur.u32()))


def parse_channel(body: bytes | memoryview) -> ChannelRec:
    cur = _Cursor(body)
    cid = cur.u16()
    schema_id = cur.u16()
    topic = cur.string()
    encoding = cur.string()
    return ChannelRec(cid, schema_id, topic, encoding, cur.string_map())


def parse_message(body: bytes | memoryview) -> MessageRec:
    if len(body) < _MSG_HEAD.size:
        raise _ShortRecordError
    cid, seq, log_time, pub_time = _MSG_HEAD.unpack_from(body, 0)
    return MessageRec(cid, seq, log_time, pub_time, bytes(body[_MSG_HEAD.size :]))


def parse_metadata(body: bytes | memoryview) -> MetadataRec:
    cur = _Cursor(body)
    name = cur.string()
    return MetadataRec(name, cur.string_map())


def parse_attachment(body: bytes | memoryview) -> AttachmentRec:
    cur = _Cursor(body)
    log_time = cur.u64()
    create_time = cur.u64()
    name = cur.string()
    media_type = cur.string()
    return AttachmentRec(log_time, create_time, name, media_type, cur.take(cur.u64()))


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


def _decompress(compression: str, data: bytes, size: int) -> bytes:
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


def _chunk_records(raw: bytes | memoryview, *, partial: bool) -> Iterator[Record]:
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
            elif opcode == Op.SCHEMA:
                yield parse_schema(body)
            elif opcode == Op.CHANNEL:
                yield parse_channel(body)
            elif opcode == 0:
                if partial:
                    return
                msg = f'invalid record opcode {opcode} inside a chunk'
                raise BagError(msg)
        except (_ShortRecordError, UnicodeDecodeError) as exc:
            if partial:
                return
            msg = 'malformed record inside a chunk'
            raise BagError(msg) from exc
        pos = body_end


def _parse_chunk(body: bytes) -> tuple[str, int, int, bytes]:
    cur = _Cursor(body)
    _, _, usize, crc = _CHUNK_HEAD.unpack(cur.take(_CHUNK_HEAD.size))
    compression = cur.string()
    data = cur.take(cur.u64())
    return compression, int(usize), int(crc), data


def _parse_chunk_prefix(body: bytes) -> tuple[str, bytes] | None:
    """Compression and available record bytes of a chunk whose body was cut off."""
    cur = _Cursor(body)
    try:
        cur.take(_CHUNK_HEAD.size)
        compression = cur.string()
        cur.u64()
    except (_ShortRecordError, UnicodeDecodeError):
        return None
    return compression, bytes(body[cur.pos :])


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
            elif opcode == Op.SCHEMA:
                yield parse_schema(body)
            elif opcode == Op.CHANNEL:
                yield parse_channel(body)
            elif opcode == Op.MESSAGE:
                yield parse_message(body)
            elif opcode == Op.METADATA:
                yield parse_metadata(body)
            elif opcode == Op.ATTACHMENT:
                yield parse_attachment(body)
            elif opcode == 0:
                report.problem = f'invalid record (opcode 0) at byte {start}'
                return
        except (_ShortRecordError, UnicodeDecodeError):
            report.problem = f'malformed {_opname(opcode)} record at byte {start}'
            return
        first = False
        report.good_bytes = start + 9 + length


def _chunk(body: bytes, report: ScanReport) -> Iterator[Record]:
    compression, usize, crc, data = _parse_chunk(body)
    report.chunks += 1
    report.chunk_compressions.add(compression or 'none')
    try:
        raw = _decompress(compression, data, usize)
    except Exception:  # unknown compression or a corrupt compressed stream
        report.dropped_chunks += 1
        return
    if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
        # Its messages cannot be trusted, but the schemas and channels it defines (the first
        # chunk of a file holds them all) are kept if they parse cleanly, so that the rest of
        # the file does not lose its channels.
        report.dropped_chunks += 1
        for record in _chunk_records(raw, partial=True):
            if isinstance(record, SchemaRec | ChannelRec) and _plausible(record):
                report.salvaged_definitions += 1
                yield record
        return
    try:
        records = list(_chunk_records(raw, partial=False))
    except BagError:
        report.dropped_chunks += 1
        return
    yield from records


_TYPE_NAME: Final = re.compile(r'^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z0-9_]+)*$')
_TOPIC_NAME: Final = re.compile(r'^/[A-Za-z0-9_~{}/]*$')


def _plausible(record: SchemaRec | ChannelRec) -> bool:
    """A definition record from a corrupt chunk that still looks exactly like one."""
    if isinstance(record, SchemaRec):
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
    for record in _chunk_records(raw, partial=True):
        if isinstance(record, MessageRec):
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
                    cur = _Cursor(body, _CHUNK_HEAD.size)
                    return cur.string()
                if head[0] in (Op.DATA_END, Op.FOOTER) or start + 9 + length > size:
                    return None
                handle.seek(length, os.SEEK_CUR)
    except (OSError, _ShortRecordError, UnicodeDecodeError):
        return None


def chunk_data(handle: BinaryIO, offset: int, length: int) -> bytes:
    """The verified, decompressed records of the chunk record at `offset` (BagError if bad)."""
    handle.seek(offset)
    record = handle.read(length)
    if len(record) != length or record[0] != Op.CHUNK:
        msg = f'no chunk record at byte {offset}'
        raise BagError(msg)
    try:
        compression, usize, crc, data = _parse_chunk(record[9:])
    except (_ShortRecordError, UnicodeDecodeError) as exc:
        msg = f'malformed chunk record at byte {offset}'
        raise BagError(msg) from exc
    try:
        raw = _decompress(compression, data, usize)
    except BagError:
        raise
    except Exception as exc:
        msg = f'chunk at byte {offset} does not decompress ({compression})'
        raise BagError(msg) from exc
    if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
        msg = f'chunk at byte {offset} fails its size/CRC check'
        raise BagError(msg)
    return raw


def message_index(handle: BinaryIO, offset: int) -> list[tuple[int, int]]:
    """(log_time, offset in the chunk's records) pairs of the MessageIndex record at `offset`."""
    handle.seek(offset)
    head = handle.read(9)
    if len(head) != 9 or head[0] != Op.MESSAGE_INDEX:
        msg = f'no message index record at byte {offset}'
        raise BagError(msg)
    (length,) = _U64.unpack_from(head, 1)
    body = handle.read(length)
    if len(body) != length or length < 6:
        msg = f'truncated message index at byte {offset}'
        raise BagError(msg)
    (size,) = _U32.unpack_from(body, 2)
    pairs = struct.iter_unpack('<QQ', body[6 : 6 + size])
    return [(int(t), int(o)) for t, o in pairs]


def messages_at(
    raw: bytes, entries: list[tuple[int, int]], channel_id: int
) -> Iterator[tuple[int, bytes]]:
    """(log_time, data) of the message records at the given chunk offsets."""
    view = memoryview(raw)
    end = len(raw)
    for _, pos in entries:
        if pos + 9 + _MSG_HEAD.size > end or raw[pos] != Op.MESSAGE:
            msg = f'message index points at byte {pos}, which holds no message'
            raise BagError(msg)
        (length,) = _U64.unpack_from(view, pos + 1)
        cid, _, log_time, _ = _MSG_HEAD.unpack_from(view, pos + 9)
        if cid != channel_id or pos + 9 + length > end:
            msg = f'message index entry at byte {pos} is inconsistent'
            raise BagError(msg)
        yield int(log_time), bytes(view[pos + 9 + _MSG_HEAD.size : pos + 9 + length])


def channel_messages(raw: bytes, channel_id: int) -> Iterator[tuple[int, bytes]]:
    """(log_time, data) of every message of a channel in a chunk, by scanning its records."""
    for record in _chunk_records(raw, partial=False):
        if isinstance(record, MessageRec) and record.channel_id == channel_id:
            yield record.log_time, record.data
