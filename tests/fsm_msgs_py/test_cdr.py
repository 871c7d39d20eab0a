"""The direct CDR codecs against rclpy's serializer (the reference) and rosbags."""

from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from fsm_msgs_py import cdr, convert
from fsm_msgs_py.errors import FrameError, MessageTypeError, NonFiniteError, StampError

TS = get_typestore(Stores.ROS2_JAZZY)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 10**9 - 1)
frames = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=40)


@given(x=finite, y=finite, stamp=stamps, frame=frames)
def test_vector3_encode_is_what_rclpy_deserializes(
    x: float, y: float, stamp: int, frame: str
) -> None:
    data = cdr.Vector3Codec(frame).encode(x, y, stamp)
    msg = deserialize_message(data, Vector3Stamped)
    assert (msg.vector.x, msg.vector.y, msg.vector.z) == (x, y, 0.0)
    assert convert.time_to_ns(msg.header.stamp) == stamp
    assert msg.header.frame_id == frame
    assert len(data) == len(serialize_message(msg))
    other = TS.deserialize_cdr(data, 'geometry_msgs/msg/Vector3Stamped')
    assert (other.vector.x, other.vector.y) == (x, y)


@given(x=finite, y=finite, z=finite, stamp=stamps, frame=frames)
def test_vector3_decode_reads_rclpy_serialization(
    x: float, y: float, z: float, stamp: int, frame: str
) -> None:
    msg = convert.array_to_vector3([x, y], stamp_ns=stamp, frame_id=frame)
    msg.vector.z = z
    assert cdr.decode_vector3(serialize_message(msg)) == (stamp, x, y)


@given(x=finite, y=finite, z=finite, stamp=stamps, frame=frames)
def test_accel_round_trip(x: float, y: float, z: float, stamp: int, frame: str) -> None:
    data = cdr.AccelCodec(frame).encode(x, y, z, stamp)
    msg = deserialize_message(data, AccelStamped)
    assert (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z) == (x, y, z)
    assert (msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) == (0.0, 0.0, 0.0)
    assert msg.header.frame_id == frame
    ref = convert.accel_to_msg((x, y, z), None, stamp_ns=stamp, frame_id=frame)
    assert cdr.decode_accel_xy(serialize_message(ref)) == (stamp, x, y)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_is_rejected_like_convert(bad: float) -> None:
    with pytest.raises(NonFiniteError):
        cdr.Vector3Codec('f').encode(bad, 0.0, 0)
    msg = convert.array_to_vector3([0.0, 0.0], stamp_ns=1)
    msg.vector.y = bad
    data = serialize_message(msg)
    with pytest.raises(NonFiniteError):
        cdr.decode_vector3(data)
    assert math.isnan(cdr.decode_vector3_unchecked(data)[2]) or math.isinf(
        cdr.decode_vector3_unchecked(data)[2]
    )
    acc = convert.accel_to_msg((0.0, 0.0, 0.0), None, stamp_ns=1, frame_id='b')
    acc.accel.angular.z = bad
    with pytest.raises(NonFiniteError):
        cdr.decode_accel_xy(serialize_message(acc))


def test_bad_stamps_and_malformed_bytes() -> None:
    with pytest.raises(StampError, match='>= 0'):
        cdr.Vector3Codec('f').encode(0.0, 0.0, -1)
    with pytest.raises(StampError, match='int32'):
        cdr.AccelCodec('f').encode(0.0, 0.0, 0.0, 2**31 * 10**9)
    msg = convert.array_to_vector3([0.0, 0.0], stamp_ns=0)
    msg.header.stamp.nanosec = 10**9
    with pytest.raises(StampError, match='nanosec'):
        cdr.decode_vector3(serialize_message(msg))
    good = serialize_message(convert.array_to_vector3([1.0, 2.0], stamp_ns=5))
    with pytest.raises(MessageTypeError, match='truncated'):
        cdr.decode_vector3(good[:-4])
    with pytest.raises(MessageTypeError, match='CDR'):
        cdr.decode_vector3(b'\x01' * 60)
    with pytest.raises(MessageTypeError):
        cdr.decode_accel_xy(good)  # a Vector3Stamped is too short for an AccelStamped


@given(x=finite, y=finite, stamp=stamps, frame=frames)
def test_big_endian_cdr_from_a_second_serializer_decodes(
    x: float, y: float, stamp: int, frame: str
) -> None:
    sec, nanosec = divmod(stamp, 10**9)
    header = TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame
    )
    v3 = TS.types['geometry_msgs/msg/Vector3']
    vec = TS.types['geometry_msgs/msg/Vector3Stamped'](header=header, vector=v3(x=x, y=y, z=1.0))
    data = TS.serialize_cdr(vec, 'geometry_msgs/msg/Vector3Stamped', little_endian=False)
    assert data[:2] == b'\x00\x00'  # really big-endian
    assert cdr.decode_vector3(bytes(data)) == (stamp, x, y)
    acc = TS.types['geometry_msgs/msg/AccelStamped'](
        header=header,
        accel=TS.types['geometry_msgs/msg/Accel'](
            linear=v3(x=x, y=y, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
        ),
    )
    data = TS.serialize_cdr(acc, 'geometry_msgs/msg/AccelStamped', little_endian=False)
    assert cdr.decode_accel_xy(bytes(data)) == (stamp, x, y)


def test_the_frame_is_checked_when_asked() -> None:
    data = cdr.Vector3Codec('fsm_mirror').encode(1.0, 2.0, 5)
    assert cdr.decode_vector3_unchecked(data, 'measured', b'fsm_mirror') == (5, 1.0, 2.0)
    assert cdr.decode_vector3_unchecked(data, 'measured') == (5, 1.0, 2.0)
    for other in ('fsm_actuator', 'fsm_mirror2', 'fsm_mirro', ''):
        wrong = cdr.Vector3Codec(other).encode(1.0, 2.0, 5)
        with pytest.raises(FrameError, match=f"frame '{other}', expected 'fsm_mirror'"):
            cdr.decode_vector3_unchecked(wrong, 'measured', b'fsm_mirror')
