"""Every CDR byte rule of the suite: the one module that packs and unpacks message bytes.

Layout (XCDR1, as every ROS 2 Jazzy RMW writes it): a 4-byte encapsulation header
(`00 01 00 00` little-endian, `00 00 00 00` big-endian), then `std_msgs/Header` (int32 sec,
uint32 nanosec, the frame id as uint32 length incl. NUL + bytes + NUL), then the payload,
aligned to its own size *relative to the end of the encapsulation header*. The frame id moves
the payload, so offsets are computed per message, never assumed; padding bytes (which Fast
CDR leaves uninitialized) and trailing padding are ignored.

Endianness policy, everywhere: decoding accepts little- and big-endian XCDR1 (a peer on a
big-endian host), encoding writes little-endian; anything else (XCDR2, garbage) is a
`MessageTypeError`. Stamps are integer nanoseconds.

Three kinds of codecs:

- scalar hot-path codecs (`Vector3Codec`, `AccelCodec`, `decode_vector3*`,
  `decode_accel*`, `decode_imu_accel_unchecked`): one message per call at 5 kHz; packing with `struct` costs about a
  microsecond where a message object and rclpy's serializer cost 10-20 us. They validate
  as `fsm_msgs_py.convert` does and raise the same typed errors;
- vectorized stamped codecs (`encode_stamped`, `decode_stamped`, `header_stamps`): numpy
  over many messages at once, for bags and the recorder;
- the JointState layout (`decode_joint_state`, `encode_joint_states`) and the controller
  state in it (`encode_controller_state`, `controller_modes`, see `topics.CONTROLLER_STATE`).

rclpy's own serializer and rosbags' are the references these are tested against.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Final, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_msgs_py.errors import FrameError, MessageTypeError, NonFiniteError, StampError
from fsm_msgs_py.topics import MODE_PREFIX
from fsm_msgs_py.units import AXES, BASE_FRAME, MIRROR_FRAME, N_AXES, NS_PER_S

_ENCAPSULATION: Final = b'\x00\x01\x00\x00'  # CDR, little endian
_HEADER_MIN: Final = 4 + 12  # encapsulation + sec, nanosec, frame-id length
_INT32_MAX: Final = 2**31 - 1
#: Byte order by byte 1 of the encapsulation header: 0 = CDR_BE, 1 = CDR_LE.
_ORDER: Final = {0: '>', 1: '<'}
_HEAD = {o: struct.Struct(f'{o}iII') for o in '<>'}  # sec, nanosec, frame-id length
_STAMP = {o: struct.Struct(f'{o}iI') for o in '<>'}
_U32 = {o: struct.Struct(f'{o}I') for o in '<>'}
_V3 = {o: struct.Struct(f'{o}3d') for o in '<>'}
_V6 = {o: struct.Struct(f'{o}6d') for o in '<>'}


def byte_order(data: bytes, what: str = 'message') -> str:
    """'<' or '>' for a plain XCDR1 message; MessageTypeError for anything else."""
    order = _ORDER.get(data[1]) if len(data) >= 4 and data[0] == 0 else None
    if order is None:
        kind = data[:2].hex() if len(data) >= 2 else 'missing'
        msg = f'{what}: encapsulation {kind} is not XCDR1 (00 01 little-, 00 00 big-endian)'
        raise MessageTypeError(msg)
    return order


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


# -- scalar hot-path codecs -------------------------------------------------------------------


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
            _ENCAPSULATION
            + _HEAD['<'].pack(sec, nanosec, self._len)
            + self._frame
            + _V3['<'].pack(x, y, 0.0)
        )


def _body(data: bytes, n_doubles: int, what: str) -> tuple[int, int, str]:
    """(stamp ns, offset of the first double, byte order) of a stamped message."""
    if len(data) < _HEADER_MIN:
        msg = f'{what}: truncated or malformed message ({len(data)} bytes)'
        raise MessageTypeError(msg)
    order = byte_order(data, what)
    sec, nanosec, slen = _HEAD[order].unpack_from(data, 4)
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
    return sec * NS_PER_S + nanosec, off, order


def decode_vector3(data: bytes, what: str = 'vector') -> tuple[int, float, float]:
    """Serialized Vector3Stamped -> (stamp ns, x, y), both finite (z is ignored by contract)."""
    stamp, off, order = _body(data, 3, what)
    x, y, _ = _V3[order].unpack_from(data, off)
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
    stamp, off, order = _body(data, 3, what)
    if frame is not None:
        _check_frame(data, frame, what)
    x, y, _ = _V3[order].unpack_from(data, off)
    return stamp, x, y


def _check_frame(data: bytes, frame: bytes, what: str) -> None:
    if data[16 : 16 + len(frame) + 1] != frame + b'\x00':
        end = data.find(b'\x00', 16)
        got = data[16 : end if end >= 0 else 16].decode(errors='replace')
        msg = f'{what}: frame {got!r}, expected {frame.decode()!r}'
        raise FrameError(msg)


#: sensor_msgs/Imu after its header: orientation (4), its covariance (9), angular velocity
#: (3), its covariance (9), linear acceleration (3), its covariance (9): all float64.
_IMU_DOUBLES: Final = 37
_IMU_LINEAR: Final = 25


def decode_accel_unchecked(
    data: bytes, what: str = 'acceleration', frame: bytes | None = None
) -> tuple[int, float, float, float, float]:
    """Serialized AccelStamped -> (stamp ns, linear x, y, angular x, y); NaN/Inf pass (the
    feedforward's guard counts them). With `frame`, another frame id raises FrameError."""
    stamp, off, order = _body(data, 6, what)
    if frame is not None:
        _check_frame(data, frame, what)
    lx, ly, _, ax, ay, _ = _V6[order].unpack_from(data, off)
    return stamp, lx, ly, ax, ay


def decode_imu_accel_unchecked(
    data: bytes, what: str = 'imu', frame: bytes | None = None
) -> tuple[int, float, float]:
    """Serialized sensor_msgs/Imu -> (stamp ns, linear acceleration x, y); NaN/Inf pass."""
    stamp, off, order = _body(data, _IMU_DOUBLES, what)
    if frame is not None:
        _check_frame(data, frame, what)
    x, y, _ = _V3[order].unpack_from(data, off + 8 * _IMU_LINEAR)
    return stamp, x, y


def decode_accel(data: bytes, what: str = 'acceleration') -> tuple[int, float, float, float, float]:
    """Serialized AccelStamped -> (stamp ns, linear x, y, angular x, y); all six finite."""
    stamp, off, order = _body(data, 6, what)
    vals = _V6[order].unpack_from(data, off)
    if not all(math.isfinite(v) for v in vals):
        msg = f'{what} must be finite, got {list(vals)}'
        raise NonFiniteError(msg)
    return stamp, vals[0], vals[1], vals[3], vals[4]


class AccelCodec:
    """AccelStamped with a fixed frame id (linear x, y, z; angular x, y, default 0)."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        self._frame, _ = _frame(frame_id)
        self._len = len(frame_id.encode()) + 1

    def encode(
        self, x: float, y: float, z: float, stamp_ns: int, ax: float = 0.0, ay: float = 0.0
    ) -> bytes:
        """Serialized AccelStamped; rejects NaN/Inf and bad stamps."""
        if not all(math.isfinite(v) for v in (x, y, z, ax, ay)):
            msg = f'acceleration must be finite, got linear [{x}, {y}, {z}] angular [{ax}, {ay}]'
            raise NonFiniteError(msg)
        sec, nanosec = _stamp_fields(stamp_ns)
        return (
            _ENCAPSULATION
            + _HEAD['<'].pack(sec, nanosec, self._len)
            + self._frame
            + _V6['<'].pack(x, y, z, ax, ay, 0.0)
        )


# -- header stamps ----------------------------------------------------------------------------


def header_stamp(data: bytes) -> int:
    """Header stamp [ns] of one stamped message."""
    sec, nsec = _STAMP[byte_order(data)].unpack_from(data, 4)
    return int(sec) * NS_PER_S + int(nsec)


def shift_stamp(data: bytes, offset_ns: int) -> bytes:
    """The same message with its header stamp moved by `offset_ns` (its byte order kept)."""
    if offset_ns == 0:
        return data
    sec, nsec = divmod(header_stamp(data) + offset_ns, NS_PER_S)
    if not 0 <= sec <= _INT32_MAX:
        msg = f'shifted stamp {sec} s out of range'
        raise StampError(msg)
    return data[:4] + _STAMP[byte_order(data)].pack(sec, nsec) + data[12:]


def header_stamps(data: Sequence[bytes]) -> NDArray[np.int64]:
    """Header stamps [ns] of stamped messages, vectorized (a message too short counts 0)."""
    if not data:
        return np.zeros(0, dtype=np.int64)
    blob = b''.join(d[:12] if len(d) >= 12 else bytes(12) for d in data)
    grid = np.frombuffer(blob, dtype=np.uint8).reshape(len(data), 12)
    little = grid[:, 1] == 1
    out = _stamps(grid, '<')
    if not little.all():
        out = np.where(little, out, _stamps(grid, '>'))
    return out


def _stamps(grid: NDArray[np.uint8], order: str) -> NDArray[np.int64]:
    sec = np.ascontiguousarray(grid[:, 4:8]).view(f'{order}i4').reshape(-1).astype(np.int64)
    nsec = np.ascontiguousarray(grid[:, 8:12]).view(f'{order}u4').reshape(-1).astype(np.int64)
    return sec * NS_PER_S + nsec


# -- vectorized stamped types ---------------------------------------------------------------


class StampedBlock(NamedTuple):
    """Decoded header-stamped messages with a fixed payload of doubles."""

    stamp_ns: NDArray[np.int64]
    values: NDArray[np.float64]  # (N, n_doubles)
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]


def decode_stamped(data: Sequence[bytes], n_doubles: int, what: str) -> StampedBlock:
    """Stamps, the `n_doubles` float64 payload and the frame ids of stamped messages.

    Messages are grouped by size, byte order and frame-id length; each group is viewed as a
    2-D byte array and its doubles are read as one strided view (Vector3Stamped: 3 doubles,
    AccelStamped: 6). MessageTypeError names the first message that does not fit.
    """
    n = len(data)
    stamps = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, n_doubles), dtype=np.float64)
    frame_index = np.zeros(n, dtype=np.intp)
    frames: dict[bytes, int] = {}
    if n == 0:
        return StampedBlock(stamps, values, (), frame_index)
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=n)
    if int(lengths.min()) < _HEADER_MIN:
        bad = int(np.argmin(lengths))
        msg = f'{what} message {bad} is truncated ({int(lengths[bad])} bytes)'
        raise MessageTypeError(msg)
    kinds = np.fromiter((d[0] << 8 | d[1] for d in data), dtype=np.int64, count=n)
    keys, group = np.unique(lengths * 65536 + kinds, return_inverse=True)
    for g, key in enumerate(keys.tolist()):
        size, kind = divmod(int(key), 65536)
        rows = np.arange(n) if keys.shape[0] == 1 else np.flatnonzero(group == g)
        order = _ORDER.get(kind & 0xFF) if kind >> 8 == 0 else None
        if order is None:
            msg = (
                f'{what} message {int(rows[0])}: encapsulation {kind:04x} is not XCDR1 '
                '(00 01 little-, 00 00 big-endian)'
            )
            raise MessageTypeError(msg)
        blob = b''.join(data) if keys.shape[0] == 1 else b''.join(data[i] for i in rows.tolist())
        grid = np.frombuffer(blob, dtype=np.uint8).reshape(rows.shape[0], size)
        stamps[rows] = _stamps(grid, order)
        slen = np.ascontiguousarray(grid[:, 12:16]).view(f'{order}u4').reshape(-1)
        for length in np.unique(slen).tolist():
            sub = np.flatnonzero(slen == length)
            offset = 4 + ((12 + length + 7) & ~7)
            end = offset + 8 * n_doubles
            if length < 1 or end > size:
                msg = (
                    f'{what} message {int(rows[sub[0]])} is truncated: frame_id of '
                    f'{length - 1} bytes needs {end} bytes, message has {size}'
                )
                raise MessageTypeError(msg)
            block = np.ascontiguousarray(grid[sub, offset:end])
            values[rows[sub]] = block.view(f'{order}f8').reshape(sub.shape[0], n_doubles)
            names = grid[sub, 16 : 16 + length - 1]
            if names.shape[0] and bool(np.all(names == names[0])):
                frame_index[rows[sub]] = frames.setdefault(bytes(names[0]), len(frames))
            else:
                uniq, inverse = np.unique(names, axis=0, return_inverse=True)
                ids = np.array(
                    [frames.setdefault(bytes(u), len(frames)) for u in uniq], dtype=np.intp
                )
                frame_index[rows[sub]] = ids[inverse.reshape(-1)]
    frame_ids = tuple(k.decode('utf-8', 'replace') for k in frames)
    return StampedBlock(stamps, values, frame_ids, frame_index)


def encode_stamped(stamps_ns: ArrayLike, values: ArrayLike, frame_id: str) -> list[bytes]:
    """Header-stamped messages with a payload of doubles (N, k), little-endian, vectorized."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    vals = np.asarray(values, dtype=np.float64).reshape(n, -1)
    if n and (int(stamps.min()) < 0 or int(stamps.max()) // NS_PER_S > _INT32_MAX):
        msg = f'stamps must be in [0, 2^31) s, got {int(stamps.min())}..{int(stamps.max())} ns'
        raise StampError(msg)
    frame = frame_id.encode() + b'\x00'
    offset = 4 + ((12 + len(frame) + 7) & ~7)  # payload aligned to 8 after the encapsulation
    size = offset + 8 * vals.shape[1]
    buf = np.zeros((n, size), dtype=np.uint8)
    buf[:, :4] = np.frombuffer(_ENCAPSULATION, dtype=np.uint8)
    sec, nsec = np.divmod(stamps, NS_PER_S)
    buf[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
    buf[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
    buf[:, 12:16] = np.frombuffer(_U32['<'].pack(len(frame)), dtype=np.uint8)
    buf[:, 16 : 16 + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
    buf[:, offset:] = vals.astype('<f8').view(np.uint8).reshape(n, -1)
    blob = buf.tobytes()
    return [blob[i * size : (i + 1) * size] for i in range(n)]


def encode_vector3_stamped(
    stamps_ns: ArrayLike, xyz: ArrayLike, frame_id: str = MIRROR_FRAME
) -> list[bytes]:
    """`geometry_msgs/Vector3Stamped` messages; `xyz` is (N, 3) or (N, 2) (z = 0)."""
    arr = np.asarray(xyz, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == 2:
        arr = np.column_stack([arr, np.zeros(arr.shape[0])])
    return encode_stamped(stamps_ns, arr.reshape(-1, 3), frame_id)


def encode_accel_stamped(
    stamps_ns: ArrayLike,
    linear: ArrayLike,
    angular: ArrayLike | None = None,
    frame_id: str = BASE_FRAME,
) -> list[bytes]:
    """`geometry_msgs/AccelStamped` messages; `linear` (N, 3) or (N, 2), angular 0 if None."""
    lin = np.asarray(linear, dtype=np.float64)
    n = lin.shape[0]
    if lin.ndim == 2 and lin.shape[1] == 2:
        lin = np.column_stack([lin, np.zeros(n)])
    ang = np.zeros((n, 3)) if angular is None else np.asarray(angular, dtype=np.float64)
    return encode_stamped(stamps_ns, np.column_stack([lin, ang]), frame_id)


# -- JointState -------------------------------------------------------------------------------


class JointStateRow(NamedTuple):
    """One decoded `sensor_msgs/JointState`."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    """Sequential XCDR1 reads with alignment relative to the body start."""

    __slots__ = ('buf', 'order', 'pos')

    def __init__(self, buf: bytes, order: str, pos: int = 4) -> None:
        self.buf = buf
        self.order = order
        self.pos = pos

    def u32(self) -> int:
        self.pos += (-(self.pos - 4)) % 4
        (value,) = _U32[self.order].unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(value)

    def string(self) -> str:
        length = self.u32()
        end = self.pos + length
        if length < 1 or end > len(self.buf):
            msg = f'string of {length} bytes at {self.pos} does not fit'
            raise ValueError(msg)
        text = self.buf[self.pos : end - 1].decode('utf-8')
        self.pos = end
        return text

    def doubles(self) -> tuple[float, ...]:
        count = self.u32()
        if count == 0:
            return ()
        self.pos += (-(self.pos - 4)) % 8
        end = self.pos + 8 * count
        if end > len(self.buf):
            msg = f'{count} doubles at {self.pos} do not fit'
            raise ValueError(msg)
        values = struct.unpack_from(f'{self.order}{count}d', self.buf, self.pos)
        self.pos = end
        return tuple(float(v) for v in values)


def decode_joint_state(data: bytes, what: str = 'JointState') -> JointStateRow:
    """One serialized `sensor_msgs/JointState` (any array lengths)."""
    order = byte_order(data, what)
    try:
        sec, nsec = _STAMP[order].unpack_from(data, 4)
        cur = _Reader(data, order, 12)
        frame = cur.string()
        names = tuple(cur.string() for _ in range(cur.u32()))
        pos, vel, eff = cur.doubles(), cur.doubles(), cur.doubles()
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        msg = f'{what} is malformed: {exc}'
        raise MessageTypeError(msg) from exc
    return JointStateRow(int(sec) * NS_PER_S + int(nsec), frame, names, pos, vel, eff)


class _Writer:
    """Builds one little-endian XCDR1 message and remembers where its doubles go."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def align(self, n: int) -> None:
        self.buf += b'\x00' * ((-(len(self.buf) - 4)) % n)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += _U32['<'].pack(value)

    def string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.u32(len(data))
        self.buf += data

    def doubles(self, count: int) -> int:
        self.u32(count)
        self.align(8)
        at = len(self.buf)
        self.buf += b'\x00' * (8 * count)
        return at


def encode_joint_states(
    stamps_ns: ArrayLike,
    names: Sequence[Sequence[str]],
    position: ArrayLike,
    velocity: ArrayLike,
    effort: ArrayLike,
    frame_id: str = MIRROR_FRAME,
) -> list[bytes]:
    """`sensor_msgs/JointState` messages, vectorized per distinct name list.

    `names[i]` names the joints of message i; position, velocity and effort are each (N, W)
    with W = len(names[i]), or (N, 0) for an empty array (JointState allows both).
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    if len(names) != n:
        msg = f'{len(names)} name lists for {n} messages'
        raise MessageTypeError(msg)
    arrays = [np.asarray(a, dtype=np.float64).reshape(n, -1) for a in (position, velocity, effort)]
    out: list[bytes] = [b''] * n
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, row in enumerate(names):
        groups.setdefault(tuple(row), []).append(i)
    sec, nsec = np.divmod(stamps, NS_PER_S)
    for row_names, rows in groups.items():
        width = len(row_names)
        if any(a.shape[1] not in (width, 0) for a in arrays):
            msg = f'arrays of width {[a.shape[1] for a in arrays]} for {width} joints'
            raise MessageTypeError(msg)
        tpl = _Writer()
        tpl.buf += b'\x00' * 8  # stamp, filled per message
        tpl.string(frame_id)
        tpl.u32(width)
        for name in row_names:
            tpl.string(name)
        at = [tpl.doubles(a.shape[1]) for a in arrays]
        idx = np.asarray(rows)
        buf = np.tile(np.frombuffer(bytes(tpl.buf), dtype=np.uint8), (idx.size, 1))
        buf[:, 4:8] = sec[idx].astype('<i4').view(np.uint8).reshape(-1, 4)
        buf[:, 8:12] = nsec[idx].astype('<u4').view(np.uint8).reshape(-1, 4)
        for start, arr in zip(at, arrays, strict=True):
            block = np.ascontiguousarray(arr[idx], dtype='<f8')
            buf[:, start : start + 8 * arr.shape[1]] = block.view(np.uint8).reshape(idx.size, -1)
        for j, i in enumerate(rows):
            out[i] = buf[j].tobytes()
    return out


def encode_controller_state(
    stamps_ns: ArrayLike,
    modes: str | Sequence[str],
    mode_ids: int | ArrayLike,
    error: ArrayLike,
    velocity: ArrayLike | None = None,
    disturbance: ArrayLike | None = None,
) -> list[bytes]:
    """`controller/state` messages in the contract layout (`topics.CONTROLLER_STATE`).

    name = [tip, tilt, mode/<mode>], position = [error, mode id], velocity = [estimate, 0],
    effort = [disturbance estimate, 0]; `modes` and `mode_ids` per message or one for all.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    n = stamps.size
    per = [modes] * n if isinstance(modes, str) else list(modes)
    ids = np.broadcast_to(np.asarray(mode_ids, dtype=np.float64), (n,))

    def padded(values: ArrayLike | None, last: NDArray[np.float64]) -> NDArray[np.float64]:
        body = np.zeros((n, N_AXES)) if values is None else np.asarray(values, dtype=np.float64)
        return np.column_stack([body.reshape(n, N_AXES), last])

    zeros = np.zeros(n)
    return encode_joint_states(
        stamps,
        [(*AXES, MODE_PREFIX + m) for m in per],
        padded(error, ids),
        padded(velocity, zeros),
        padded(disturbance, zeros),
    )


class ControllerStateCodec:
    """One `controller/state` message per call, for the controller's 5-kHz path.

    The bytes from the frame id to the arrays depend on the mode only, so each mode's layout
    is built once (as `encode_controller_state` builds it) and a sample packs its stamp and
    nine doubles into a copy. Rejects NaN/Inf like `convert.state_to_msg`.
    """

    def __init__(self, frame_id: str = MIRROR_FRAME) -> None:
        self.frame_id = frame_id
        self._layouts: dict[str, tuple[bytes, int, int, int]] = {}

    def _layout(self, mode: str) -> tuple[bytes, int, int, int]:
        layout = self._layouts.get(mode)
        if layout is None:
            if not mode or '/' in mode:
                msg = f'mode must be a non-empty name without "/", got {mode!r}'
                raise MessageTypeError(msg)
            tpl = _Writer()
            tpl.buf += b'\x00' * 8
            tpl.string(self.frame_id)
            tpl.u32(N_AXES + 1)
            for name in (*AXES, MODE_PREFIX + mode):
                tpl.string(name)
            at_pos, at_vel, at_eff = (tpl.doubles(N_AXES + 1) for _ in range(3))
            layout = (bytes(tpl.buf), at_pos, at_vel, at_eff)
            self._layouts[mode] = layout
        return layout

    def encode(
        self,
        stamp_ns: int,
        mode: str,
        mode_id: int,
        error: tuple[float, float],
        velocity: tuple[float, float],
        disturbance: tuple[float, float],
    ) -> bytes:
        """The serialized JointState of one sample (layout of `topics.CONTROLLER_STATE`)."""
        values = (*error, *velocity, *disturbance)
        if not all(math.isfinite(v) for v in values):
            msg = f'controller state must be finite, got {list(values)}'
            raise NonFiniteError(msg)
        tpl, at_pos, at_vel, at_eff = self._layout(mode)
        buf = bytearray(tpl)
        _STAMP['<'].pack_into(buf, 4, *_stamp_fields(stamp_ns))
        _V3['<'].pack_into(buf, at_pos, error[0], error[1], float(mode_id))
        _V3['<'].pack_into(buf, at_vel, velocity[0], velocity[1], 0.0)
        _V3['<'].pack_into(buf, at_eff, disturbance[0], disturbance[1], 0.0)
        return bytes(buf)


def _names_end(data: bytes, order: str) -> tuple[int, tuple[str, ...]]:
    """Offset after the `name` sequence of a JointState, and the names."""
    cur = _Reader(data, order, 12)
    cur.string()  # frame_id
    names = tuple(cur.string() for _ in range(cur.u32()))
    return cur.pos, names


def controller_modes(data: Sequence[bytes]) -> tuple[NDArray[np.int64], list[str]]:
    """Stamps and mode names of `controller/state` messages, without decoding the arrays.

    Messages of one mode share the bytes from the frame id to the end of the names, so each
    distinct prefix is parsed (and its layout checked) once; the rest is a dictionary lookup.
    """
    known: dict[int, dict[bytes, str]] = {}
    modes: list[str] = []
    for i, d in enumerate(data):
        what = f'controller state message {i}'
        if len(d) < _HEADER_MIN:
            msg = f'{what} is truncated ({len(d)} bytes)'
            raise MessageTypeError(msg)
        order = byte_order(d, what)
        for end, table in known.items():
            mode = table.get(d[1:2] + d[12:end])
            if mode is not None:
                modes.append(mode)
                break
        else:
            try:
                end, names = _names_end(d, order)
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                msg = f'{what} is malformed: {exc}'
                raise MessageTypeError(msg) from exc
            if (
                len(names) != N_AXES + 1
                or names[:N_AXES] != AXES
                or not names[N_AXES].startswith(MODE_PREFIX)
            ):
                msg = f'controller state names must be [tip, tilt, mode/<mode>], got {list(names)}'
                raise MessageTypeError(msg)
            mode = names[N_AXES][len(MODE_PREFIX) :]
            known.setdefault(end, {})[d[1:2] + d[12:end]] = mode
            modes.append(mode)
    return header_stamps(data), modes
