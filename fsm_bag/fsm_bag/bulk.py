"""The indexed bulk read path: the messages of one channel, chunk by chunk, by the index.

`BagReader.topic_data` reads a topic through the chunk and message indexes of a complete
file: each chunk is read and verified once (`chunk_data`), the channel's MessageIndex says
where its messages lie (`message_index`), and those records are sliced out without parsing
the others (`messages_at`). Record layouts follow the MCAP specification
(https://mcap.dev/spec); the tolerant record scanner (`fsm_bag.scanner`) does the rest.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from typing import BinaryIO, Final

from mcap.records import Message

from fsm_bag.errors import BagError
from fsm_bag.scanner import Op, ShortRecordError, chunk_records, decompress, parse_chunk

_U32: Final = struct.Struct('<I')
_U64: Final = struct.Struct('<Q')
_MSG_HEAD: Final = struct.Struct('<HIQQ')


def chunk_data(handle: BinaryIO, offset: int, length: int) -> bytes:
    """The verified, decompressed records of the chunk record at `offset` (BagError if bad)."""
    handle.seek(offset)
    record = handle.read(length)
    if len(record) != length or record[0] != Op.CHUNK:
        msg = f'no chunk record at byte {offset}'
        raise BagError(msg)
    try:
        chunk = parse_chunk(record[9:])
    except (ShortRecordError, UnicodeDecodeError) as exc:
        msg = f'malformed chunk record at byte {offset}'
        raise BagError(msg) from exc
    try:
        raw = decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
    except BagError:
        raise
    except Exception as exc:
        msg = f'chunk at byte {offset} does not decompress ({chunk.compression})'
        raise BagError(msg) from exc
    crc = chunk.uncompressed_crc
    if len(raw) != chunk.uncompressed_size or (crc and zlib.crc32(raw) != crc):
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
    for record in chunk_records(raw, partial=False):
        if isinstance(record, Message) and record.channel_id == channel_id:
            yield record.log_time, record.data
