"""Watchdog, NaN inputs and clean shutdown of real node processes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from std_msgs.msg import String

from fsm_msgs_py.convert import array_to_vector3, time_to_ns, vector3_to_array
from fsm_runtime import qos_profiles

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent


def _node(exe: str, params: Path) -> list[str]:
    """The command line of one node of the suite under /fsm with a parameter file."""
    return [str(BIN / exe), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(params)]


def _controller_diag(listener) -> list[tuple[int, str, dict[str, str]]]:
    out = []
    for arr in listener.get('/diagnostics'):
        for st in arr.status:
            if st.name.endswith('/controller'):
                out.append(
                    (
                        st.level[0] if isinstance(st.level, bytes) else int(st.level),
                        st.message,
                        {kv.key: kv.value for kv in st.values},
                    )
                )
    return out


@pytest.mark.parametrize('busy', [0, 1], indirect=True, ids=['idle', 'beside-1-busy'])
def test_watchdog_trips_on_plant_loss_and_recovers(
    tmp_path: Path, procs, listener, params_file, busy: int
) -> None:
    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_LOSSLESS)
    listener.subscribe('/diagnostics', DiagnosticArray, qos_profiles.EVENTS)
    params = params_file(
        {
            'controller': {'watchdog_timeout': 0.2},
            'plant_sim': {'disturbance': 'none', 'sensor.noise_rms': 1e-6},
        }
    )
    ctl = procs.start(
        _node('fsm-controller', params),
        name='controller',
    )
    plant = procs.start(
        _node('fsm-plant-sim', params),
        name='plant',
    )
    listener.wait_for(lambda: len(listener.get('/fsm/command')) > 500, 60, 'the loop to run')
    procs.stop(plant, signal.SIGKILL)
    n_before = len(listener.get('/fsm/command'))
    listener.wait_for(
        lambda: any(level == 2 for level, _, _ in _controller_diag(listener)),
        10,
        'an ERROR diagnostic',
    )

    def zero_commands() -> list[Any]:
        cmds = listener.get('/fsm/command')[n_before - 1 :]
        return [m for m in cmds if m.vector.x == 0.0 and m.vector.y == 0.0]

    # the 0 V command goes out just before the diagnostic, on another topic: the listener
    # may take the two in either order
    listener.wait_for(lambda: bool(zero_commands()), 5, 'the watchdog to command 0 V')
    _level, message, values = next(d for d in _controller_diag(listener) if d[0] == 2)
    assert 'watchdog' in message
    assert values['watchdog'] == 'tripped'
    # a new plant process: the controller accepts its fresh clock and recovers
    n_zero = len(listener.get('/fsm/command'))
    plant2 = procs.start(
        _node('fsm-plant-sim', params),
        name='plant2',
    )
    try:
        listener.wait_for(
            lambda: len(listener.get('/fsm/command')) > n_zero + 500, 60, 'the loop to resume'
        )
    except BaseException:  # pytest's Failed: say what the two nodes said
        pytest.fail(
            'the loop did not resume after the plant restart\n--- controller\n'
            + procs.output(ctl)[-3000:]
            + '\n--- plant2\n'
            + procs.output(plant2)[-3000:]
        )
    after = listener.get('/fsm/command')[n_zero + 100 :]
    assert any(m.vector.x != 0.0 for m in after)
    listener.wait_for(lambda: _controller_diag(listener)[-1][0] == 0, 10, 'diagnostics back to OK')
    assert _controller_diag(listener)[-1][2]['watchdog'] == 'ok'
    assert ctl.poll() is None
    assert procs.stop(plant2) == 0
    assert procs.stop(ctl) == 0


def _wait_until_the_controller_hears_us(listener) -> None:
    """Our command reader matched at the controller too: its latched mode has arrived.

    Matched on our side is not enough; commands sent before the controller learns of our
    reader never reach it.
    """
    listener.subscribe('/fsm/controller/mode', String, qos_profiles.LATCHED)
    listener.wait_for(lambda: listener.get('/fsm/controller/mode'), 30, 'the latched mode')


def test_nan_measurements_never_reach_the_command(procs, listener, params_file) -> None:
    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_LOSSLESS)
    listener.subscribe('/diagnostics', DiagnosticArray, qos_profiles.EVENTS)
    params = params_file({'controller': {'watchdog_timeout': 5.0, 'mode': 'arc'}})
    ctl = procs.start(
        _node('fsm-controller', params),
        name='controller',
    )
    pub = listener.node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    listener.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the controller to subscribe')
    _wait_until_the_controller_hears_us(listener)
    rng = np.random.default_rng(0)
    bad_values = [math.nan, math.inf, -math.inf, 1e300]
    sent = 0
    for k in range(400):
        y = rng.normal(0, 5e-5, 2)
        if k % 7 == 3:
            y[k % 2] = bad_values[k % 4]
        msg = Vector3Stamped()
        msg.header.frame_id = 'fsm_mirror'
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 200000, 10**9)
        msg.vector.x, msg.vector.y = float(y[0]), float(y[1])
        pub.publish(msg)
        sent += 1
        if k % 50 == 10:  # a command fed back as a measurement (wrong wiring): dropped
            wrong = array_to_vector3([5.0, -5.0], stamp_ns=k * 200000 + 1, frame_id='fsm_actuator')
            pub.publish(wrong)
        time.sleep(0.001)
    malformed = array_to_vector3([0.0, 0.0], stamp_ns=0)
    malformed.header.stamp.nanosec = 2**32 - 1  # out of range: dropped, counted
    pub.publish(malformed)
    listener.wait_for(
        lambda: len(listener.get('/fsm/command')) >= sent, 20, 'one command per measurement'
    )
    cmds = listener.get('/fsm/command')
    u = np.array([vector3_to_array(m)[1] for m in cmds])
    assert np.all(np.isfinite(u))
    assert np.all(np.abs(u) <= 10.0)
    # an element with a bad input holds the previous command of that element
    by_stamp = {time_to_ns(m.header.stamp): vector3_to_array(m)[1] for m in cmds}
    for k in range(1, 400):
        if k % 7 == 3:
            axis = k % 2
            assert by_stamp[k * 200000][axis] == by_stamp[(k - 1) * 200000][axis]
    expected = sum(1 for k in range(400) if k % 7 == 3)
    listener.wait_for(
        lambda: any(
            int(d[2].get('rejected_inputs', 0)) >= expected for d in _controller_diag(listener)
        ),
        10,
        'counters',
    )
    last = _controller_diag(listener)[-1][2]
    assert int(last['rejected_inputs']) == expected
    assert int(last['malformed_messages']) + int(last['stale_stamps']) >= 1
    assert int(last['wrong_frame_messages']) == 8
    assert all(time_to_ns(m.header.stamp) % 200000 == 0 for m in cmds)  # none answered
    assert procs.stop(ctl) == 0


@pytest.mark.parametrize('busy', [0, 1], indirect=True, ids=['idle', 'beside-1-busy'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_launch_stops_everything_within_2_s(tmp_path: Path, procs, sig: int, busy: int) -> None:
    launch = procs.start(
        [str(BIN / 'fsm-launch'), '--log-dir', str(tmp_path / 'logs'), '--duration', '120'],
        name='launch',
    )
    deadline = time.monotonic() + 60
    logs = tmp_path / 'logs'
    while time.monotonic() < deadline:
        text = (logs / 'plant_sim.log').read_text() if (logs / 'plant_sim.log').exists() else ''
        if 'graph complete' in text:
            break
        time.sleep(0.1)
    else:
        pytest.fail('the graph did not start: ' + procs.output(launch))
    out = subprocess.run(
        ['ps', '-o', 'pid=', '--ppid', str(launch.pid)], capture_output=True, text=True, check=False
    )
    children = [int(p) for p in out.stdout.split()]
    assert len(children) == 3
    t0 = time.monotonic()
    os.kill(launch.pid, sig)
    launch.wait(timeout=10)
    elapsed = time.monotonic() - t0
    assert launch.returncode == 0, procs.output(launch)
    assert elapsed < 2.0
    for pid in children:
        assert (
            not Path(f'/proc/{pid}').exists()
            or 'zombie' in Path(f'/proc/{pid}/status').read_text().lower()
        )
    text = procs.output(launch)
    assert 'vibration (0)' in text
    assert 'controller (0)' in text
    assert 'plant_sim (0)' in text


def _fsm_ctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / 'fsm-ctl'), *args], capture_output=True, text=True, timeout=60, check=False
    )


def test_node_level_ranges_are_enforced_on_set_and_at_start(procs, params_file) -> None:
    """Ranges of node parameters (not in any core config) reject like the core's do."""
    ctl = procs.start(
        [str(BIN / 'fsm-controller'), '--ros-args', '-r', '__ns:=/fsm'], name='controller'
    )
    for param, value, reason in (
        ('watchdog_timeout', '-1', 'watchdog_timeout must be >= 0.0001, got -1'),
        ('watchdog_timeout', 'nan', 'watchdog_timeout must be >= 0.0001, got nan'),
        ('state_every', '-1', 'state_every must be >= 0, got -1'),
        ('pid.p', 'nan', 'pid.p'),  # a core parameter: the core's reason
        ('pid.p', '1e400', 'pid.p'),
    ):
        bad = _fsm_ctl('set', 'controller', param, value)
        assert bad.returncode == 1, bad.stdout + bad.stderr
        assert reason in bad.stderr
    assert _fsm_ctl('get', 'controller', 'watchdog_timeout').stdout.strip() == '0.2'
    ok = _fsm_ctl('set', 'controller', 'watchdog_timeout', '1e-3')
    assert ok.returncode == 0, ok.stderr
    assert _fsm_ctl('get', 'controller', 'watchdog_timeout').stdout.strip() == '0.001'
    assert procs.stop(ctl) == 0
    # the same range from a parameter file ends the node with the reason
    params = params_file({'controller': {'watchdog_timeout': -1.0}})
    bad = subprocess.run(
        _node('fsm-controller', params),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bad.returncode != 0
    assert 'watchdog_timeout must be >= 0.0001, got -1' in bad.stderr + bad.stdout


def test_a_sensor_stuck_on_an_impossible_value_trips_the_watchdog(procs, listener) -> None:
    """Finite but beyond MEASUREMENT_LIMIT on one axis: the law holds, the watchdog acts.

    The controller starts with a 10-s watchdog; the 0.2-s one set at run time must take
    effect at once (the check timer follows it).
    """
    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_LOSSLESS)
    listener.subscribe('/diagnostics', DiagnosticArray, qos_profiles.EVENTS)
    ctl = procs.start(
        [
            str(BIN / 'fsm-controller'),
            '--ros-args',
            '-r',
            '__ns:=/fsm',
            '-p',
            'watchdog_timeout:=10.0',
        ],
        name='controller',
    )
    pub = listener.node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    listener.wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the controller to subscribe')
    _wait_until_the_controller_hears_us(listener)
    ok = _fsm_ctl('set', 'controller', 'watchdog_timeout', '0.2')
    assert ok.returncode == 0, ok.stderr
    k = 0

    def send(y: list[float], n: int) -> None:
        nonlocal k
        for _ in range(n):
            pub.publish(array_to_vector3(y, stamp_ns=k * 200000))
            k += 1
            time.sleep(0.001)

    send([1e-4, -1e-4], 100)  # a good loop: commands are non-zero
    listener.wait_for(lambda: len(listener.get('/fsm/command')) >= 100, 20, 'commands')
    assert any(vector3_to_array(m)[1][1] != 0.0 for m in listener.get('/fsm/command'))
    t_stuck = time.monotonic()
    while not any(level == 2 for level, _, _ in _controller_diag(listener)):
        send([1e-4, 5.0], 20)  # axis y stuck at 5 rad (finite, impossible)
        assert time.monotonic() - t_stuck < 2.0, 'the watchdog did not trip within 2 s'
    _level, message, values = next(d for d in _controller_diag(listener) if d[0] == 2)
    assert 'watchdog' in message
    assert values['watchdog'] == 'tripped'
    send([1e-4, 5.0], 50)
    k_trip = k
    listener.wait_for(lambda: len(listener.get('/fsm/command')) >= k - 1, 10, 'commands')
    after = [
        vector3_to_array(m)[1]
        for m in listener.get('/fsm/command')
        if time_to_ns(m.header.stamp) >= (k_trip - 50) * 200000
    ]
    assert len(after) >= 50
    assert all(np.all(u == 0.0) for u in after), 'tripped: 0 V on every axis'
    t_ok = time.monotonic()  # the sensor recovers, so does the loop (keep it fed: 0.2 s)
    while _controller_diag(listener)[-1][2]['watchdog'] != 'ok':
        send([1e-4, -1e-4], 20)
        assert time.monotonic() - t_ok < 10.0, 'the watchdog did not clear'
    last = listener.get('/fsm/command')[-1]
    assert np.any(vector3_to_array(last)[1] != 0.0)
    # a velocity-sensor law cannot run here: rejected with the reason, nothing changes
    bad = _fsm_ctl('set', 'controller', 'velocity.source', 'measured')
    assert bad.returncode == 1
    assert 'needs a velocity sensor signal' in bad.stderr
    assert _fsm_ctl('get', 'controller', 'velocity.source').stdout.strip() == 'difference'
    assert ctl.poll() is None
    assert procs.stop(ctl) == 0


@pytest.mark.parametrize('delay', [0.2, 0.7, 1.5])
def test_ctrl_c_during_start_up_is_clean(tmp_path: Path, procs, delay: float) -> None:
    """A terminal's Ctrl-C reaches the launcher and its nodes while they are still importing.

    Whenever it comes, every process leaves with exit code 0 and no traceback.
    """
    logs = tmp_path / 'logs'
    launch = procs.start(
        [str(BIN / 'fsm-launch'), '--log-dir', str(logs), '--record', str(tmp_path / 'bag')],
        name='launch',
    )
    time.sleep(delay)
    # the whole process group, as a terminal does
    os.killpg(launch.pid, signal.SIGINT)
    code = launch.wait(timeout=30)
    out = procs.output(launch)
    node_logs = {p.name: p.read_text() for p in logs.glob('*.log')} if logs.exists() else {}
    assert code == 0, f'{out}\n{node_logs}'

    for text in node_logs.values():
        assert 'Traceback' not in text, text
    if 'stopped' in out:  # nodes had been started: each left with 0
        codes = out.split('stopped', 1)[1]
        assert '(-' not in codes, out
        assert '(1)' not in codes, out
        assert '(2)' not in codes, out
    assert 'Traceback' not in out


def _set_raw(listener, node: str, name: str, value: Any) -> Any:
    """Set one parameter through the node's real SetParameters service with a value of the
    type rclpy infers from `value` (an int stays an INTEGER, as a YAML tool would send it)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = listener.node.create_client(SetParameters, f'/fsm/{node}/set_parameters')
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(
        SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    )
    deadline = time.monotonic() + 30
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    listener.node.destroy_client(client)
    assert future.done(), 'no answer from the parameter service'
    return future.result().results[0]


def test_integers_are_taken_for_doubles_at_start_and_on_set(procs, listener, params_file) -> None:
    """`pid.p: 100` (an integer for a double gain) and `model.num: [455000]` (an integer array
    for a double array) in a --params-file start the nodes; an integer set through the
    parameter service is taken as the double; a string for a number is still refused."""
    params = params_file(
        {'controller': {'pid.p': 100, 'pid.i': 0}, 'plant_sim': {'model.num': [455000]}}
    )
    ctl = procs.start(
        _node('fsm-controller', params),
        name='controller',
    )
    plant = procs.start(
        _node('fsm-plant-sim', params),
        name='plant_sim',
    )
    assert _fsm_ctl('get', 'controller', 'pid.p').stdout.strip() == '100.0'
    got = _fsm_ctl('get', 'plant_sim', 'model.num')
    assert got.stdout.strip() == '[455000.0]', got.stdout + got.stderr
    ok = _set_raw(listener, 'controller', 'pid.p', 250)
    assert ok.successful, ok.reason
    assert _fsm_ctl('get', 'controller', 'pid.p').stdout.strip() == '250.0'
    # the core still validates the widened value with its own reason
    neg = _set_raw(listener, 'controller', 'pid.p', -1)
    assert not neg.successful
    assert 'pid.p' in neg.reason
    text = _set_raw(listener, 'controller', 'pid.p', 'abc')
    assert not text.successful
    assert _fsm_ctl('get', 'controller', 'pid.p').stdout.strip() == '250.0'
    assert procs.stop(ctl) == 0
    assert procs.stop(plant) == 0
    # a string for a number in a parameter file: one line with the reason, not a traceback
    bad = subprocess.run(
        _node('fsm-controller', params_file({'controller': {'pid.p': 'abc'}}, name='bad.yaml')),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert bad.returncode != 0
    out = bad.stderr + bad.stdout
    assert "invalid parameter pid.p: expected double, got string 'abc'" in out, out
    assert 'Traceback' not in out, out
