"""Validated conversions between numpy arrays and the contract's messages.

Arrays hold one value per axis (tip, tilt), SI units. Every converter rejects wrong lengths
and NaN/Inf with a typed error, so a malformed value never gets past the contract. Stamps
travel as integer nanoseconds inside the suite.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from numpy.typing import ArrayLike, NDArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fsm_msgs_py.errors import MessageTypeError, NonFiniteError, ShapeError, StampError
from fsm_msgs_py.topics import MODE_PREFIX, TopicSpec
from fsm_msgs_py.units import AXES, MIRROR_FRAME, N_AXES, NS_PER_S

_INT32_MAX = 2**31 - 1


def message_class(spec: TopicSpec | str) -> Any:
    """The generated Python class of a topic's type (`pkg/msg/Name`)."""
    typename = spec.type if isinstance(spec, TopicSpec) else spec
    try:
        pkg, kind, name = typename.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError) as exc:
        msg = f'cannot import message type {typename!r}: {exc}'
        raise MessageTypeError(msg) from exc


# -- stamps ---------------------------------------------------------------------------------


def ns_to_time(ns: int) -> Time:
    """Nanoseconds since the epoch of the clock -> `builtin_interfaces/Time`."""
    if not isinstance(ns, int | np.integer):
        msg = f'stamp must be integer nanoseconds, got {type(ns).__name__}'
        raise StampError(msg)
    ns = int(ns)
    if ns < 0:
        msg = f'stamp must be >= 0 ns, got {ns}'
        raise StampError(msg)
    sec, nanosec = divmod(ns, NS_PER_S)
    if sec > _INT32_MAX:
        msg = f'stamp {ns} ns overflows builtin_interfaces/Time (int32 seconds)'
        raise StampError(msg)
    return Time(sec=sec, nanosec=nanosec)


def time_to_ns(stamp: Any) -> int:
    """`builtin_interfaces/Time` -> nanoseconds; rejects out-of-range fields."""
    try:
        sec = int(stamp.sec)
        nanosec = int(stamp.nanosec)
    except (AttributeError, TypeError, ValueError) as exc:
        msg = f'not a builtin_interfaces/Time: {stamp!r}'
        raise StampError(msg) from exc
    if sec < 0:
        msg = f'stamp seconds must be >= 0, got {sec}'
        raise StampError(msg)
    if not 0 <= nanosec < NS_PER_S:
        msg = f'stamp nanosec must be in [0, 1e9), got {nanosec}'
        raise StampError(msg)
    return sec * NS_PER_S + nanosec


class StampSequence:
    """Checks that stamps of one stream strictly increase (duplicates are rejected too)."""

    def __init__(self, *, topic: str = 'stream', allow_equal: bool = False) -> None:
        self.topic = topic
        self.allow_equal = allow_equal
        self.last_ns: int | None = None

    def check(self, ns: int) -> int:
        """Accept `ns` if it moves forward, else raise `StampError` (state unchanged)."""
        last = self.last_ns
        if last is not None and (ns < last or (ns == last and not self.allow_equal)):
            msg = f'{self.topic}: non-monotonic stamp {ns} ns after {last} ns'
            raise StampError(msg)
        self.last_ns = ns
        return ns

    def reset(self) -> None:
        """Forget the last stamp (after a restart of the publisher or a clock reset)."""
        self.last_ns = None


# -- arrays ---------------------------------------------------------------------------------


def _checked_pair(values: ArrayLike, what: str) -> tuple[float, float]:
    """Exactly one finite float per axis."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (N_AXES,):
        msg = f'{what} needs {N_AXES} values ({", ".join(AXES)}), got shape {arr.shape}'
        raise ShapeError(msg)
    a, b = float(arr[0]), float(arr[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        msg = f'{what} must be finite, got [{a}, {b}]'
        raise NonFiniteError(msg)
    return a, b


def _checked_vector(values: ArrayLike | None, size: int, what: str) -> NDArray[np.float64]:
    arr = np.zeros(size) if values is None else np.asarray(values, dtype=float)
    if arr.shape != (size,):
        msg = f'{what} needs {size} values, got shape {arr.shape}'
        raise ShapeError(msg)
    if not np.all(np.isfinite(arr)):
        msg = f'{what} must be finite, got {arr.tolist()}'
        raise NonFiniteError(msg)
    return arr


def array_to_vector3(
    values: ArrayLike, *, stamp_ns: int, frame_id: str = MIRROR_FRAME, what: str = 'vector'
) -> Vector3Stamped:
    """Per-axis array (tip, tilt) -> `Vector3Stamped` (x tip, y tilt, z 0)."""
    a, b = _checked_pair(values, what)
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.vector.x = a
    msg.vector.y = b
    return msg


def vector3_to_array(msg: Any, *, what: str = 'vector') -> tuple[int, NDArray[np.float64]]:
    """`Vector3Stamped` -> (stamp ns, array (tip, tilt)); z is ignored by contract."""
    try:
        header, vec = msg.header, msg.vector
        x, y = float(vec.x), float(vec.y)
    except (AttributeError, TypeError, ValueError) as exc:
        text = f'{what}: not a geometry_msgs/Vector3Stamped ({type(msg).__name__})'
        raise MessageTypeError(text) from exc
    stamp = time_to_ns(header.stamp)
    if not (math.isfinite(x) and math.isfinite(y)):
        text = f'{what} must be finite, got [{x}, {y}]'
        raise NonFiniteError(text)
    return stamp, np.array((x, y))


def accel_to_msg(
    linear: ArrayLike,
    angular: ArrayLike | None = None,
    *,
    stamp_ns: int,
    frame_id: str,
) -> AccelStamped:
    """Linear (3, m/s^2) and angular (3, rad/s^2) acceleration -> `AccelStamped`."""
    lin = _checked_vector(linear, 3, 'linear acceleration')
    ang = _checked_vector(angular, 3, 'angular acceleration')
    msg = AccelStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z = (float(v) for v in lin)
    msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z = (float(v) for v in ang)
    return msg


def msg_to_accel(msg: Any) -> tuple[int, NDArray[np.float64], NDArray[np.float64]]:
    """`AccelStamped` -> (stamp ns, linear (3,), angular (3,)), all finite."""
    try:
        lin_m, ang_m = msg.accel.linear, msg.accel.angular
        lin = np.array((lin_m.x, lin_m.y, lin_m.z), dtype=float)
        ang = np.array((ang_m.x, ang_m.y, ang_m.z), dtype=float)
        stamp_field = msg.header.stamp
    except (AttributeError, TypeError, ValueError) as exc:
        text = f'not a geometry_msgs/AccelStamped ({type(msg).__name__})'
        raise MessageTypeError(text) from exc
    stamp = time_to_ns(stamp_field)
    if not (np.all(np.isfinite(lin)) and np.all(np.isfinite(ang))):
        text = f'acceleration must be finite, got linear {lin.tolist()} angular {ang.tolist()}'
        raise NonFiniteError(text)
    return stamp, lin, ang


def clock_msg(ns: int) -> Clock:
    """`/clock` message for simulated time `ns`."""
    return Clock(clock=ns_to_time(ns))


# -- controller state -----------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class ControllerState:
    """What the controller publishes on `controller/state` each sample (SI units)."""

    stamp_ns: int
    mode: str
    mode_id: int
    error: NDArray[np.float64]
    velocity: NDArray[np.float64]
    disturbance: NDArray[np.float64]


def state_to_msg(state: ControllerState, *, frame_id: str = MIRROR_FRAME) -> JointState:
    """`ControllerState` -> `JointState` (layout documented in `topics.CONTROLLER_STATE`)."""
    if not state.mode or '/' in state.mode:
        text = f'mode must be a non-empty name without "/", got {state.mode!r}'
        raise ShapeError(text)
    err = _checked_pair(state.error, 'error')
    vel = _checked_pair(state.velocity, 'velocity estimate')
    dist = _checked_pair(state.disturbance, 'disturbance estimate')
    msg = JointState()
    msg.header.stamp = ns_to_time(state.stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = [*AXES, MODE_PREFIX + state.mode]
    msg.position = [err[0], err[1], float(state.mode_id)]
    msg.velocity = [vel[0], vel[1], 0.0]
    msg.effort = [dist[0], dist[1], 0.0]
    return msg


def msg_to_state(msg: Any) -> ControllerState:
    """`JointState` in the controller-state layout -> `ControllerState`."""
    try:
        names = list(msg.name)
        pos, vel, eff = list(msg.position), list(msg.velocity), list(msg.effort)
        stamp_field = msg.header.stamp
    except (AttributeError, TypeError) as exc:
        text = f'not a sensor_msgs/JointState ({type(msg).__name__})'
        raise MessageTypeError(text) from exc
    n = N_AXES + 1
    if len(names) != n or names[:N_AXES] != list(AXES) or not names[N_AXES].startswith(MODE_PREFIX):
        text = f'controller state names must be [{", ".join(AXES)}, mode/<mode>], got {names}'
        raise ShapeError(text)
    if not (len(pos) == len(vel) == len(eff) == n):
        text = f'controller state arrays need {n} entries, got {len(pos)}/{len(vel)}/{len(eff)}'
        raise ShapeError(text)
    values = np.array([pos, vel, eff], dtype=float)
    if not np.all(np.isfinite(values)):
        text = 'controller state values must be finite'
        raise NonFiniteError(text)
    return ControllerState(
        stamp_ns=time_to_ns(stamp_field),
        mode=names[N_AXES][len(MODE_PREFIX) :],
        mode_id=round(values[0, N_AXES]),
        error=values[0, :N_AXES].copy(),
        velocity=values[1, :N_AXES].copy(),
        disturbance=values[2, :N_AXES].copy(),
    )


# -- arrays for the analysis topics -----------------------------------------------------------


def matrix_to_multiarray(matrix: ArrayLike, *, labels: Sequence[str]) -> Float64MultiArray:
    """2-D array -> `Float64MultiArray` (row-major, dim labels = `labels`)."""
    mat = np.asarray(matrix, dtype=float)
    if mat.ndim != 2 or len(labels) != 2:
        text = f'need a 2-D array and two dim labels, got shape {mat.shape} and {list(labels)}'
        raise ShapeError(text)
    msg = Float64MultiArray()
    rows, cols = mat.shape
    msg.layout.dim = [
        MultiArrayDimension(label=labels[0], size=rows, stride=rows * cols),
        MultiArrayDimension(label=labels[1], size=cols, stride=cols),
    ]
    msg.data = mat.ravel().tolist()
    return msg


def multiarray_to_matrix(msg: Any) -> NDArray[np.float64]:
    """`Float64MultiArray` with two dims -> 2-D array."""
    dims = list(msg.layout.dim)
    if len(dims) != 2:
        text = f'expected a 2-D Float64MultiArray, got {len(dims)} dims'
        raise ShapeError(text)
    data = np.asarray(msg.data, dtype=float)
    rows, cols = int(dims[0].size), int(dims[1].size)
    if data.size != rows * cols:
        text = f'Float64MultiArray has {data.size} values for a {rows}x{cols} layout'
        raise ShapeError(text)
    return data.reshape(rows, cols)
