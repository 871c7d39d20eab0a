"""Contract conversions: real ROS serialization, decoded by a second library (rosbags)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from fsm_msgs_py import convert, topics
from fsm_msgs_py.errors import MessageTypeError, NonFiniteError, ShapeError, StampError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9)


@given(values=st.tuples(finite, finite), stamp=stamps)
def test_vector3_round_trip_through_cdr_and_rosbags(
    values: tuple[float, float], stamp: int
) -> None:
    msg = convert.array_to_vector3(values, stamp_ns=stamp, frame_id='fsm_mirror')
    raw = serialize_message(msg)
    other = TYPESTORE.deserialize_cdr(raw, topics.MEASURED.type)
    assert (other.vector.x, other.vector.y, other.vector.z) == (values[0], values[1], 0.0)
    assert other.header.stamp.sec * 10**9 + other.header.stamp.nanosec == stamp
    assert other.header.frame_id == 'fsm_mirror'
    # and back: rosbags serializes, rclpy deserializes, the contract decodes
    back = deserialize_message(
        bytes(TYPESTORE.serialize_cdr(other, topics.MEASURED.type)), type(msg)
    )
    got_stamp, got = convert.vector3_to_array(back)
    assert got_stamp == stamp
    assert got.tolist() == list(values)


@given(lin=st.tuples(finite, finite, finite), ang=st.tuples(finite, finite, finite), stamp=stamps)
def test_accel_round_trip(lin: tuple[float, ...], ang: tuple[float, ...], stamp: int) -> None:
    msg = convert.accel_to_msg(lin, ang, stamp_ns=stamp, frame_id='fsm_base')
    other = TYPESTORE.deserialize_cdr(serialize_message(msg), topics.BASE_ACCEL.type)
    assert (other.accel.linear.x, other.accel.linear.y, other.accel.linear.z) == lin
    assert (other.accel.angular.x, other.accel.angular.y, other.accel.angular.z) == ang
    back = deserialize_message(
        bytes(TYPESTORE.serialize_cdr(other, topics.BASE_ACCEL.type)), type(msg)
    )
    got_stamp, got_lin, got_ang = convert.msg_to_accel(back)
    assert got_stamp == stamp
    assert tuple(got_lin) == lin
    assert tuple(got_ang) == ang


@given(
    err=st.tuples(finite, finite),
    vel=st.tuples(finite, finite),
    dist=st.tuples(finite, finite),
    mode=st.sampled_from(['pid', 'dob', 'arc']),
    mode_id=st.integers(0, 100),
    stamp=stamps,
)
def test_controller_state_round_trip(
    err: tuple[float, float],
    vel: tuple[float, float],
    dist: tuple[float, float],
    mode: str,
    mode_id: int,
    stamp: int,
) -> None:
    state = convert.ControllerState(
        stamp_ns=stamp,
        mode=mode,
        mode_id=mode_id,
        error=np.array(err),
        velocity=np.array(vel),
        disturbance=np.array(dist),
    )
    msg = convert.state_to_msg(state)
    other = TYPESTORE.deserialize_cdr(serialize_message(msg), topics.CONTROLLER_STATE.type)
    assert list(other.name) == ['tip', 'tilt', f'mode/{mode}']
    assert other.position.tolist() == [*err, float(mode_id)]
    assert other.effort.tolist() == [*dist, 0.0]
    back = convert.msg_to_state(
        deserialize_message(
            bytes(TYPESTORE.serialize_cdr(other, topics.CONTROLLER_STATE.type)), type(msg)
        )
    )
    assert back.mode == mode
    assert back.mode_id == mode_id
    assert back.stamp_ns == stamp
    assert back.error.tolist() == list(err)
    assert back.velocity.tolist() == list(vel)
    assert back.disturbance.tolist() == list(dist)


@given(ns=stamps)
def test_stamp_round_trip(ns: int) -> None:
    stamp = convert.ns_to_time(ns)
    assert 0 <= stamp.nanosec < 10**9
    assert convert.time_to_ns(stamp) == ns


@given(values=st.lists(finite, min_size=0, max_size=6).filter(lambda v: len(v) != 2))
def test_wrong_length_is_a_shape_error(values: list[float]) -> None:
    with pytest.raises(ShapeError, match='needs 2 values'):
        convert.array_to_vector3(values, stamp_ns=0)


@given(good=finite, bad=non_finite, index=st.integers(0, 1))
def test_non_finite_vector_is_rejected(good: float, bad: float, index: int) -> None:
    values = [good, good]
    values[index] = bad
    with pytest.raises(NonFiniteError, match='finite'):
        convert.array_to_vector3(values, stamp_ns=0)
    msg = convert.array_to_vector3([good, good], stamp_ns=0)
    if index == 0:
        msg.vector.x = bad
    else:
        msg.vector.y = bad
    with pytest.raises(NonFiniteError):
        convert.vector3_to_array(msg)


@given(bad=non_finite, index=st.integers(0, 5))
def test_non_finite_accel_is_rejected(bad: float, index: int) -> None:
    lin, ang = [0.0] * 3, [0.0] * 3
    (lin if index < 3 else ang)[index % 3] = bad
    with pytest.raises(NonFiniteError):
        convert.accel_to_msg(lin, ang, stamp_ns=0, frame_id='b')
    msg = convert.accel_to_msg([0.0] * 3, None, stamp_ns=0, frame_id='b')
    setattr(msg.accel.linear if index < 3 else msg.accel.angular, 'xyz'[index % 3], bad)
    with pytest.raises(NonFiniteError):
        convert.msg_to_accel(msg)


@given(values=st.lists(finite, max_size=5).filter(lambda v: len(v) != 3))
def test_accel_wrong_length(values: list[float]) -> None:
    with pytest.raises(ShapeError, match='needs 3 values'):
        convert.accel_to_msg(values, None, stamp_ns=0, frame_id='b')


@given(bad=non_finite, field=st.sampled_from(['error', 'velocity', 'disturbance']))
def test_non_finite_state_is_rejected(bad: float, field: str) -> None:
    fields = {'error': np.zeros(2), 'velocity': np.zeros(2), 'disturbance': np.zeros(2)}
    fields[field] = np.array([bad, 0.0])
    state = convert.ControllerState(stamp_ns=1, mode='pid', mode_id=0, **fields)
    with pytest.raises(NonFiniteError):
        convert.state_to_msg(state)


def test_malformed_state_message_is_rejected() -> None:
    state = convert.ControllerState(
        stamp_ns=1,
        mode='arc',
        mode_id=2,
        error=np.zeros(2),
        velocity=np.zeros(2),
        disturbance=np.zeros(2),
    )
    msg = convert.state_to_msg(state)
    msg.name = ['tip', 'tilt', 'arc']
    with pytest.raises(ShapeError, match='mode/<mode>'):
        convert.msg_to_state(msg)
    msg = convert.state_to_msg(state)
    msg.effort = [0.0]
    with pytest.raises(ShapeError, match='3 entries'):
        convert.msg_to_state(msg)
    with pytest.raises(MessageTypeError):
        convert.msg_to_state(object())


@given(ns=st.integers(max_value=-1))
def test_negative_stamp(ns: int) -> None:
    with pytest.raises(StampError, match='>= 0'):
        convert.ns_to_time(ns)


def test_bad_time_fields() -> None:
    stamp = convert.ns_to_time(5)
    stamp.nanosec = 10**9 - 1
    assert convert.time_to_ns(stamp) == 10**9 - 1
    with pytest.raises(StampError, match='int32'):
        convert.ns_to_time(2**31 * 10**9)
    with pytest.raises(StampError, match='integer'):
        convert.ns_to_time(1.5)  # type: ignore[arg-type]
    with pytest.raises(StampError, match='Time'):
        convert.time_to_ns(object())


@given(seq=st.lists(st.integers(0, 10**12), min_size=2, max_size=30))
def test_stamp_sequence_rejects_non_monotonic(seq: list[int]) -> None:
    checker = convert.StampSequence(topic='measured')
    last = None
    for ns in seq:
        if last is not None and ns <= last:
            with pytest.raises(StampError, match='non-monotonic'):
                checker.check(ns)
            assert checker.last_ns == last  # a rejected stamp changes nothing
        else:
            checker.check(ns)
            last = ns


def test_vector3_rejects_other_types() -> None:
    with pytest.raises(MessageTypeError, match='Vector3Stamped'):
        convert.vector3_to_array(convert.clock_msg(0))


def test_multiarray_round_trip() -> None:
    mat = np.arange(6.0).reshape(2, 3)
    msg = convert.matrix_to_multiarray(mat, labels=['axis', 'stat'])
    other = TYPESTORE.deserialize_cdr(serialize_message(msg), topics.ERROR_STATS.type)
    assert [d.label for d in other.layout.dim] == ['axis', 'stat']
    assert np.array_equal(convert.multiarray_to_matrix(msg), mat)
    msg.data = [1.0]
    with pytest.raises(ShapeError):
        convert.multiarray_to_matrix(msg)


def test_message_class_for_every_topic() -> None:
    for spec in topics.ALL_TOPICS:
        cls = convert.message_class(spec)
        assert TYPESTORE.types[spec.type] is not None
        assert cls.__name__ == spec.type.rsplit('/', 1)[-1]
    with pytest.raises(MessageTypeError):
        convert.message_class('nope/msg/Nothing')


def test_resolve_and_lookup() -> None:
    assert topics.resolve('measured') == '/fsm/measured'
    assert topics.resolve('measured', 'lab/fsm1') == '/lab/fsm1/measured'
    assert topics.resolve('/clock', 'x') == '/clock'
    assert topics.resolve('command', '/') == '/command'
    assert topics.spec_for('/fsm/controller/state') is topics.CONTROLLER_STATE
    with pytest.raises(KeyError, match='unknown topic'):
        topics.spec_for('nope')
