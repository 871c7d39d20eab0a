"""The controller node's feedforward input: the guard of the accelerometer, and the IMU."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from waiting import wait_for

from fsm_msgs_py.convert import time_to_ns, vector3_to_array
from fsm_runtime import qos_profiles

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
STEP_NS = 200_000  # 5 kHz


def _controller_diag(listener) -> list[tuple[int, str, dict[str, str]]]:
    out = []
    for arr in listener.get('/diagnostics'):
        for st in arr.status:
            if st.name.endswith('/controller'):
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
    return out


def _start_controller(procs, listener, params_file, params: dict) -> object:
    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_LOSSLESS)
    listener.subscribe('/diagnostics', DiagnosticArray, qos_profiles.EVENTS)
    listener.subscribe('/fsm/controller/mode', String, qos_profiles.LATCHED)
    path = params_file({'controller': {'watchdog_timeout': 5.0, **params}})
    ctl = procs.start(
        [str(BIN / 'fsm-controller'), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(path)],
        name='controller',
    )
    # our command reader matched at the controller too (its latched mode arrived)
    listener.wait_for(lambda: listener.get('/fsm/controller/mode'), 30, 'the latched mode')
    return ctl


def _measured(k: int, y: tuple[float, float] = (0.0, 0.0)) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.frame_id = 'fsm_mirror'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * STEP_NS, 10**9)
    msg.vector.x, msg.vector.y = y
    return msg


def _accel(k: int, a: tuple[float, float], frame: str = 'fsm_base') -> AccelStamped:
    msg = AccelStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * STEP_NS, 10**9)
    msg.accel.linear.x, msg.accel.linear.y = a
    return msg


def test_bad_accelerometer_readings_drop_the_feedforward_not_the_feedback(
    procs, listener, params_file
) -> None:
    ctl = _start_controller(
        procs,
        listener,
        params_file,
        {
            'mode': 'pid',
            'feedforward.mode': 'fixed',
            'feedforward.fixed.gain': [0.01, 0.01],
            # a reading that never comes is given up when the next measurement arrives; the
            # wall-clock bound only ends a wait nobody else ends
            'accelerometer_timeout': 0.5,
        },
    )
    pub_m = listener.node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    pub_a = listener.node.create_publisher(
        AccelStamped, '/fsm/accelerometer', qos_profiles.STREAM_PUB
    )
    listener.wait_for(
        lambda: pub_m.get_subscription_count() > 0 and pub_a.get_subscription_count() > 0,
        30,
        'the controller to subscribe measured and accelerometer',
    )
    bad = [math.nan, math.inf, -math.inf, 1e300]
    n, rejected, wrong, missing = 600, 0, 0, 0
    for k in range(n):
        a = (5.0 * math.sin(k * 0.05), 2.0)
        if k % 13 == 5:
            a = (bad[k % 4], 2.0)  # rejected: the whole reading
            rejected += 1
            pub_a.publish(_accel(k, a))
        elif k % 17 == 6:
            pub_a.publish(_accel(k, a, frame='somewhere_else'))  # wrong wiring: dropped
            wrong += 1
        elif k % 101 == 50:
            missing += 1  # never comes: the measurement waits, then goes on without it
        else:
            pub_a.publish(_accel(k, a))
        pub_m.publish(_measured(k))
        if k % 101 != 50:
            # A plant's pace: the next sample after this one's command. Free-running, DDS
            # delivers the two topics in either order on a busy computer, and a reading behind
            # the next measurement is rightly given up (too late) and counted with the
            # missing. After a missing reading the next measurement comes at once and ends
            # the wait.
            wait_for(
                lambda k=k: len(listener.get('/fsm/command')) > k,
                10,
                f'the command of sample {k}',
                poll=0.0005,
            )
    listener.wait_for(
        lambda: len(listener.get('/fsm/command')) >= n, 30, 'one command per measurement'
    )
    cmds = {
        time_to_ns(m.header.stamp): vector3_to_array(m)[1] for m in listener.get('/fsm/command')
    }
    assert sorted(cmds) == [k * STEP_NS for k in range(n)]  # the feedback went on, every sample
    u = np.array([cmds[k * STEP_NS] for k in range(n)])
    assert np.all(np.isfinite(u))
    assert np.all(np.abs(u) <= 10.0)
    assert np.max(np.abs(u[:, 1])) > 1e-3  # the feedforward did act (-k a on tilt)
    listener.wait_for(
        lambda: any(
            int(d[2].get('rejected_accels', 0)) >= rejected for d in _controller_diag(listener)
        ),
        10,
        'the counters',
    )
    diags = _controller_diag(listener)
    last = diags[-1][2]
    assert int(last['rejected_accels']) == rejected
    assert int(last['wrong_frame_accels']) == wrong
    assert int(last['missing_accels']) == missing
    assert int(last['feedforward_dropouts']) == rejected + wrong + missing
    assert procs.stop(ctl) == 0


def test_a_gimbal_imu_drives_the_feedforward(procs, listener, params_file) -> None:
    ctl = _start_controller(
        procs,
        listener,
        params_file,
        {
            'mode': 'pid',
            'feedforward.mode': 'fixed',
            'feedforward.fade_s': 0.0,
            'feedforward.fixed.gain': [0.01, 0.02],
            'accelerometer_type': 'imu',
            'accelerometer_frame_id': 'gimbal_imu',
        },
    )
    pub_m = listener.node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    pub_i = listener.node.create_publisher(Imu, '/fsm/accelerometer', qos_profiles.STREAM_PUB)
    listener.wait_for(
        lambda: pub_m.get_subscription_count() > 0 and pub_i.get_subscription_count() > 0,
        30,
        'the controller to subscribe the IMU',
    )
    n = 400
    for k in range(n):
        imu = Imu()
        imu.header.frame_id = 'gimbal_imu'
        imu.header.stamp.sec, imu.header.stamp.nanosec = divmod(k * STEP_NS, 10**9)
        imu.orientation.w = 1.0
        imu.angular_velocity.x = 3.0  # not an acceleration: must not be read as one
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (
            10.0,
            -5.0,
            9.8,
        )
        pub_i.publish(imu)
        pub_m.publish(_measured(k))
        time.sleep(0.001)
    listener.wait_for(lambda: len(listener.get('/fsm/command')) >= n, 30, 'the commands')
    cmds = {
        time_to_ns(m.header.stamp): vector3_to_array(m)[1] for m in listener.get('/fsm/command')
    }
    # zero error: the command is the feedforward alone, -k a at DC once the roll-off settled
    np.testing.assert_allclose(cmds[(n - 1) * STEP_NS], [-0.01 * 10.0, -0.02 * -5.0], rtol=1e-3)
    assert procs.stop(ctl) == 0
