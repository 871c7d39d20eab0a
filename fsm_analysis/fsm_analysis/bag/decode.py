"""Fast decoding of the suite's high-rate message types into numpy series.

The stamped types share a layout (XCDR1, little-endian, as every ROS 2 Jazzy RMW writes it):
a 4-byte encapsulation header (`00 01 00 00`), then `std_msgs/Header` (int32 sec, uint32
nanosec, string frame_id as uint32 length incl. NUL + bytes), then the payload aligned to 8
bytes *relative to the end of the encapsulation header*. The frame_id length moves the
payload, so offsets are computed per message, never assumed; padding bytes (which Fast CDR
leaves uninitialized) and trailing padding are ignored.

Vector3Stamped and AccelStamped are decoded vectorized: messages are grouped by size and
frame_id length, each group is viewed as a 2-D byte array and the doubles are read as one
strided view. JointState has variable-length arrays and is parsed per message with `struct`.
Big-endian or XCDR2 payloads are rejected with a BagError (no ROS 2 Jazzy RMW emits them).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_analysis.bag.reader import BagReader
from fsm_analysis.errors import BagError
from fsm_msgs_py.units import AXES, N_AXES

VECTOR3_STAMPED: Final = 'geometry_msgs/msg/Vector3Stamped'
ACCEL_STAMPED: Final = 'geometry_msgs/msg/AccelStamped'
JOINT_STATE: Final = 'sensor_msgs/msg/JointState'
#: Prefix of the mode entry in the controller-state JointState (`fsm_msgs_py.convert`).
MODE_PREFIX: Final = 'mode/'

_CDR_LE: Final = b'\x00\x01'
_NS: Final = 1_000_000_000
_HEADER_MIN: Final = 4 + 12  # encapsulation + sec, nanosec, frame_id length


@dataclass(frozen=True, kw_only=True, eq=False)
class Vector3Series:
    """geometry_msgs/Vector3Stamped samples: x tip, y tilt, z (see the topic contract)."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    vector: NDArray[np.float64]  # (N, 3)
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    @property
    def x(self) -> NDArray[np.float64]:
        return self.vector[:, 0]

    @property
    def y(self) -> NDArray[np.float64]:
        return self.vector[:, 1]

    @property
    def z(self) -> NDArray[np.float64]:
        return self.vector[:, 2]


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelSeries:
    """geometry_msgs/AccelStamped samples."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    linear: NDArray[np.float64]  # (N, 3)
    angular: NDArray[np.float64]  # (N, 3)
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True, eq=False)
class JointStateSeries:
    """sensor_msgs/JointState samples; arrays NaN-padded to the longest message."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    name_sets: tuple[tuple[str, ...], ...]
    name_index: NDArray[np.intp]
    position: NDArray[np.float64]  # (N, W)
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True, eq=False)
class ControllerStateSeries:
    """`controller/state` in the contract layout (`fsm_msgs_py.topics.CONTROLLER_STATE`)."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    error: NDArray[np.float64]  # (N, 2) rad: tip, tilt
    velocity: NDArray[np.float64]  # (N, 2) rad/s
    disturbance: NDArray[np.float64]  # (N, 2) V, input-equivalent
    mode_id: NDArray[np.int64]
    modes: tuple[str, ...]
    mode_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    @property
    def mode(self) -> NDArray[np.str_]:
        """Mode name per sample."""
        return np.asarray(self.modes, dtype=np.str_)[self.mode_index]


# -- vectorized stamped types -----------------------------------------------------------------


def _log_times(log_time_ns: ArrayLike | None, n: int) -> NDArray[np.int64]:
    if log_time_ns is None:
        return np.zeros(n, dtype=np.int64)
    out = np.asarray(log_time_ns, dtype=np.int64).reshape(-1)
    if out.shape[0] != n:
        msg = f'{out.shape[0]} log times for {n} messages'
        raise BagError(msg)
    return out


def _decode_stamped(
    data: Sequence[bytes], n_doubles: int, what: str
) -> tuple[NDArray[np.int64], NDArray[np.float64], tuple[str, ...], NDArray[np.intp]]:
    """Header stamps, the `n_doubles` float64 payload, and frame ids of stamped messages."""
    n = len(data)
    stamps = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, n_doubles), dtype=np.float64)
    frame_index = np.zeros(n, dtype=np.intp)
    frames: dict[bytes, int] = {}
    if n == 0:
        return stamps, values, (), frame_index
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=n)
    if int(lengths.min()) < _HEADER_MIN:
        bad = int(np.argmin(lengths))
        msg = f'{what} message {bad} is truncated ({int(lengths[bad])} bytes)'
        raise BagError(msg)
    sizes, size_group = np.unique(lengths, return_inverse=True)
    single = sizes.shape[0] == 1
    for g, size in enumerate(sizes.tolist()):
        rows = np.arange(n) if single else np.flatnonzero(size_group == g)
        blob = b''.join(data) if single else b''.join(data[i] for i in rows.tolist())
        grid = np.frombuffer(blob, dtype=np.uint8).reshape(rows.shape[0], size)
        encap = grid[:, 0:2]
        if not (np.all(encap[:, 0] == 0) and np.all(encap[:, 1] == 1)):
            first = int(np.flatnonzero((encap[:, 0] != 0) | (encap[:, 1] != 1))[0])
            kind = bytes(encap[first]).hex()
            msg = (
                f'{what} message {int(rows[first])}: encapsulation {kind} is not '
                'little-endian XCDR1 (00 01)'
            )
            raise BagError(msg)
        sec = np.ascontiguousarray(grid[:, 4:8]).view('<i4').reshape(-1).astype(np.int64)
        nsec = np.ascontiguousarray(grid[:, 8:12]).view('<u4').reshape(-1).astype(np.int64)
        stamps[rows] = sec * _NS + nsec
        slen = np.ascontiguousarray(grid[:, 12:16]).view('<u4').reshape(-1).astype(np.int64)
        for length in np.unique(slen).tolist():
            sub = np.flatnonzero(slen == length)
            offset = 4 + ((12 + length + 7) & ~7)
            end = offset + 8 * n_doubles
            if end > size:
                msg = (
                    f'{what} message {int(rows[sub[0]])} is truncated: frame_id of '
                    f'{length - 1} bytes needs {end} bytes, message has {size}'
                )
                raise BagError(msg)
            block = np.ascontiguousarray(grid[sub, offset:end])
            values[rows[sub]] = block.view('<f8').reshape(sub.shape[0], n_doubles)
            names = grid[sub, 16 : 16 + max(length - 1, 0)]
            if names.shape[0] and bool(np.all(names == names[0])):
                key = bytes(names[0])
                frame_index[rows[sub]] = frames.setdefault(key, len(frames))
            else:
                uniq, inverse = np.unique(names, axis=0, return_inverse=True)
                ids = np.array(
                    [frames.setdefault(bytes(u), len(frames)) for u in uniq], dtype=np.intp
                )
                frame_index[rows[sub]] = ids[inverse.reshape(-1)]
    frame_ids = tuple(k.decode('utf-8', 'replace') for k in frames)
    return stamps, values, frame_ids, frame_index


def decode_vector3_stamped(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> Vector3Series:
    """CDR geometry_msgs/Vector3Stamped messages -> `Vector3Series`."""
    stamps, values, frame_ids, frame_index = _decode_stamped(data, 3, 'Vector3Stamped')
    return Vector3Series(
        log_time_ns=_log_times(log_time_ns, len(data)),
        stamp_ns=stamps,
        vector=values,
        frame_ids=frame_ids,
        frame_index=frame_index,
    )


def decode_accel_stamped(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> AccelSeries:
    """CDR geometry_msgs/AccelStamped messages -> `AccelSeries`."""
    stamps, values, frame_ids, frame_index = _decode_stamped(data, 6, 'AccelStamped')
    return AccelSeries(
        log_time_ns=_log_times(log_time_ns, len(data)),
        stamp_ns=stamps,
        linear=values[:, :3].copy(),
        angular=values[:, 3:].copy(),
        frame_ids=frame_ids,
        frame_index=frame_index,
    )


# -- JointState -------------------------------------------------------------------------------

_U32: Final = struct.Struct('<I')
_STAMP: Final = struct.Struct('<iI')


class _Cdr:
    """Minimal little-endian XCDR1 reader (alignment relative to the body start)."""

    __slots__ = ('buf', 'pos')

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[0:2] != _CDR_LE:
            kind = buf[0:2].hex() if len(buf) >= 2 else 'missing'
            msg = f'encapsulation {kind} is not little-endian XCDR1 (00 01)'
            raise ValueError(msg)
        self.buf = buf
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def u32(self) -> int:
        self.align(4)
        (value,) = _U32.unpack_from(self.buf, self.pos)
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
        self.align(8)
        end = self.pos + 8 * count
        if end > len(self.buf):
            msg = f'{count} doubles at {self.pos} do not fit'
            raise ValueError(msg)
        values = struct.unpack_from(f'<{count}d', self.buf, self.pos)
        self.pos = end
        return tuple(float(v) for v in values)


def decode_joint_state(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> JointStateSeries:
    """CDR sensor_msgs/JointState messages -> `JointStateSeries` (any array lengths)."""
    n = len(data)
    stamps = np.zeros(n, dtype=np.int64)
    frames: dict[str, int] = {}
    frame_index = np.zeros(n, dtype=np.intp)
    name_sets: dict[tuple[str, ...], int] = {}
    name_index = np.zeros(n, dtype=np.intp)
    rows: list[tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = []
    width = 0
    for i, raw in enumerate(data):
        try:
            cur = _Cdr(raw)
            sec, nsec = _STAMP.unpack_from(raw, 4)
            cur.pos = 12
            frame = cur.string()
            names = tuple(cur.string() for _ in range(cur.u32()))
            pos, vel, eff = cur.doubles(), cur.doubles(), cur.doubles()
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            msg = f'JointState message {i} is malformed: {exc}'
            raise BagError(msg) from exc
        stamps[i] = int(sec) * _NS + int(nsec)
        frame_index[i] = frames.setdefault(frame, len(frames))
        name_index[i] = name_sets.setdefault(names, len(name_sets))
        rows.append((pos, vel, eff))
        width = max(width, len(pos), len(vel), len(eff))
    arrays = [np.full((n, width), np.nan, dtype=np.float64) for _ in range(3)]
    for i, fields in enumerate(rows):
        for array, values in zip(arrays, fields, strict=True):
            if values:
                array[i, : len(values)] = values
    return JointStateSeries(
        log_time_ns=_log_times(log_time_ns, n),
        stamp_ns=stamps,
        name_sets=tuple(name_sets),
        name_index=name_index,
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
        frame_ids=tuple(frames),
        frame_index=frame_index,
    )


def controller_state(series: JointStateSeries) -> ControllerStateSeries:
    """Interpret JointState samples in the controller-state layout, validating it.

    Layout: name = [tip, tilt, mode/<mode>], position = [error tip, error tilt, mode id],
    velocity = [velocity estimate tip, tilt, 0], effort = [disturbance tip, tilt, 0].
    """
    n_entries = N_AXES + 1
    modes: dict[str, int] = {}
    set_mode: list[int] = []
    for names in series.name_sets:
        if (
            len(names) != n_entries
            or names[:N_AXES] != AXES
            or not names[N_AXES].startswith(MODE_PREFIX)
        ):
            msg = f'controller state names must be [{", ".join(AXES)}, mode/<mode>], got {names}'
            raise BagError(msg)
        set_mode.append(modes.setdefault(names[N_AXES][len(MODE_PREFIX) :], len(modes)))
    if len(series) and series.position.shape[1] != n_entries:
        msg = f'controller state arrays need {n_entries} entries, got {series.position.shape[1]}'
        raise BagError(msg)
    cols = slice(0, N_AXES)
    block = np.stack([series.position, series.velocity, series.effort])
    if len(series) and not np.all(np.isfinite(block)):
        msg = 'controller state values must be finite and complete (3 entries per array)'
        raise BagError(msg)
    mode_of_set = np.asarray(set_mode, dtype=np.intp)
    return ControllerStateSeries(
        log_time_ns=series.log_time_ns,
        stamp_ns=series.stamp_ns,
        error=series.position[:, cols].copy(),
        velocity=series.velocity[:, cols].copy(),
        disturbance=series.effort[:, cols].copy(),
        mode_id=np.rint(series.position[:, N_AXES]).astype(np.int64)
        if len(series)
        else np.zeros(0, dtype=np.int64),
        modes=tuple(modes),
        mode_index=mode_of_set[series.name_index] if len(series) else np.zeros(0, dtype=np.intp),
    )


# -- from a bag -------------------------------------------------------------------------------


def _collect(bag: BagReader, topic: str, msgtype: str) -> tuple[list[bytes], list[int]]:
    info = bag.topics.get(topic)
    if info is None:
        msg = f'topic {topic} is not in bag {bag.path}'
        raise BagError(msg)
    if info.msgtype != msgtype:
        msg = f'topic {topic} carries {info.msgtype}, not {msgtype}'
        raise BagError(msg)
    times, data = bag.topic_data(topic)
    return data, times


def read_vector3(bag: BagReader, topic: str) -> Vector3Series:
    """All Vector3Stamped samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, VECTOR3_STAMPED)
    return decode_vector3_stamped(data, times)


def read_accel(bag: BagReader, topic: str) -> AccelSeries:
    """All AccelStamped samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, ACCEL_STAMPED)
    return decode_accel_stamped(data, times)


def read_joint_state(bag: BagReader, topic: str) -> JointStateSeries:
    """All JointState samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, JOINT_STATE)
    return decode_joint_state(data, times)


def read_controller_state(bag: BagReader, topic: str) -> ControllerStateSeries:
    """`controller/state` samples of `topic` in the contract layout."""
    return controller_state(read_joint_state(bag, topic))
