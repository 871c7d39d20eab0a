"""Direct CDR codecs for the contract's per-sample messages (the lock-step hot path).

A Vector3Stamped or AccelStamped is a fixed layout in little-endian CDR (XCDR1): the 4-byte
encapsulation header, `int32 sec`, `uint32 nanosec`, the frame id as `uint32 length` + bytes +
NUL, padding to 8 bytes (counted from the end of the encapsulation header), then the doubles.
Packing and unpacking that with `struct` costs about a microsecond, where building a message
object and letting rclpy (de)serialize it costs 10-20 us per message -- at 5 kHz, on two
cores, that is a sizeable part of a lock-step sample. The codecs validate exactly as
`fsm_msgs_py.convert` does and raise the same typed errors; rclpy's own serializer is the
reference they are tested against.
"""

from __future__ import annotations

import math
import struct
from typing import Final

from fsm_msgs_py.errors import FrameError, MessageTypeError, NonFiniteError, StampError
from fsm_msgs_py.units import NS_PER_S

_ENCAPSULATION: Final = b'\x00\x01\x00\x00'  # CDR, little endian
_HEAD = struct.Struct('<iII')  # sec, nanosec, frame-id length
_V3 = struct.Struct('<3d')
_V6 = struct.Struct('<6d')
# Decoding also accepts big-endian CDR (a peer on a big-endian host); keyed by byte 1 of the
# encapsulation header: 0 = CDR_BE, 1 = CDR_LE.
_DEC = {
    0: (struct.Struct('>iII'), struct.Struct('>3d'), struct.Struct('>6d')),
    1: (_HEAD, _V3, _V6),
}
_INT32_MAX = 2**31 - 1


def _frame(frame_id: str) -> tuple[bytes, int]:
    raw = frame_id.encode() + b'\x00'
    body = 12 + len(raw)  # sec + nanosec + length + string
    pad = (-body) % 8
    return raw + b'\x00' * pad, body + pad


def _stamp_fields(stamp_ns: int) -> tuple[int, int]:
    if stamp_ns < 0:
        msg = f'stamp must be >= 0 ns, got {stamp_ns}'
        raise StampError(msg)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    if sec > _INT32_MAX:
        msg = f'stamp {stamp_ns} ns overflows builtin_interfaces/Time (int32 seconds)'
        raise StampError(msg)
    return sec, nanosec


class Vector3Codec:
    """Vector3Stamped with a fixed frame id: encode (x, y) at a stamp, decode any frame id."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        self._frame, self._offset = _frame(frame_id)
        self._len = len(frame_id.encode()) + 1

    def encode(self, x: float, y: float, stamp_ns: int, what: str = 'vector') -> bytes:
        """Serialized Vector3Stamped (x, y, z = 0); rejects NaN/Inf and bad stamps."""
        if not (math.isfinite(x) and math.isfinite(y)):
            msg = f'{what} must be finite, got [{x}, {y}]'
            raise NonFiniteError(msg)
        sec, nanosec = _stamp_fields(stamp_ns)
        return (
            _ENCAPSULATION + _HEAD.pack(sec, nanosec, self._len) + self._frame + _V3.pack(x, y, 0.0)
        )


def _body(data: bytes, n_doubles: int, what: str) -> tuple[int, int, struct.Struct]:
    """(stamp ns, offset of the first doubles, their unpacker) of a stamped message."""
    codecs = _DEC.get(data[1]) if len(data) >= 16 and data[0] == 0 else None
    if codecs is None:
        msg = f'{what}: not a plain CDR message ({len(data)} bytes)'
        raise MessageTypeError(msg)
    head, v3, v6 = codecs
    sec, nanosec, slen = head.unpack_from(data, 4)
    rel = 12 + slen
    rel += (-rel) % 8
    off = 4 + rel
    if slen < 1 or off + 8 * n_doubles > len(data):
        msg = f'{what}: truncated or malformed message ({len(data)} bytes)'
        raise MessageTypeError(msg)
    if sec < 0:
        msg = f'stamp seconds must be >= 0, got {sec}'
        raise StampError(msg)
    if nanosec >= NS_PER_S:
        msg = f'stamp nanosec must be in [0, 1e9), got {nanosec}'
        raise StampError(msg)
    return sec * NS_PER_S + nanosec, off, v3 if n_doubles == 3 else v6


def decode_vector3(data: bytes, what: str = 'vector') -> tuple[int, float, float]:
    """Serialized Vector3Stamped -> (stamp ns, x, y), both finite (z is ignored by contract)."""
    stamp, off, v3 = _body(data, 3, what)
    x, y, _ = v3.unpack_from(data, off)
    if not (math.isfinite(x) and math.isfinite(y)):
        msg = f'{what} must be finite, got [{x}, {y}]'
        raise NonFiniteError(msg)
    return stamp, x, y


def decode_vector3_unchecked(
    data: bytes, what: str = 'vector', frame: bytes | None = None
) -> tuple[int, float, float]:
    """As `decode_vector3`, but NaN/Inf values pass (the control law holds and counts them).

    With `frame` (the encoded frame id), a message in another frame raises FrameError.
    """
    stamp, off, v3 = _body(data, 3, what)
    if frame is not None and data[16 : 16 + len(frame) + 1] != frame + b'\x00':
        end = data.find(b'\x00', 16)
        got = data[16 : end if end >= 0 else 16].decode(errors='replace')
        msg = f'{what}: frame {got!r}, expected {frame.decode()!r}'
        raise FrameError(msg)
    x, y, _ = v3.unpack_from(data, off)
    return stamp, x, y


def decode_accel_xy(data: bytes, what: str = 'acceleration') -> tuple[int, float, float]:
    """Serialized AccelStamped -> (stamp ns, linear x, linear y); all six values finite."""
    stamp, off, v6 = _body(data, 6, what)
    vals = v6.unpack_from(data, off)
    if not all(math.isfinite(v) for v in vals):
        msg = f'{what} must be finite, got {list(vals)}'
        raise NonFiniteError(msg)
    return stamp, vals[0], vals[1]


class AccelCodec:
    """AccelStamped with a fixed frame id (linear x, y, z; angular 0)."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        self._frame, _ = _frame(frame_id)
        self._len = len(frame_id.encode()) + 1

    def encode(self, x: float, y: float, z: float, stamp_ns: int) -> bytes:
        """Serialized AccelStamped; rejects NaN/Inf and bad stamps."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            msg = f'linear acceleration must be finite, got [{x}, {y}, {z}]'
            raise NonFiniteError(msg)
        sec, nanosec = _stamp_fields(stamp_ns)
        return (
            _ENCAPSULATION
            + _HEAD.pack(sec, nanosec, self._len)
            + self._frame
            + _V6.pack(x, y, z, 0.0, 0.0, 0.0)
        )
