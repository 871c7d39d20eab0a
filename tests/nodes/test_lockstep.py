"""The lock-step graph (separate processes, real DDS) against the offline engine."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from fsm_analysis.engine import base_motion, simulate
from fsm_analysis.scenario import load_scenario
from fsm_bringup.paramfile import node_params, to_ros_yaml
from fsm_msgs_py.convert import msg_to_state, time_to_ns, vector3_to_array
from fsm_runtime import qos_profiles

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
N = 3000  # 0.6 s at 5 kHz: ~10 periods of the slowest closed-loop mode


#: The test's listener is a recorder: transient-local, so it has every sample from sample 0
#: whatever the discovery timing (fsm_msgs_py.qos).
LISTEN = qos_profiles.STREAM_SUB_RECORDER


def _graph_params(tmp_path: Path, mode: str, extra: dict[str, dict] | None = None) -> Path:
    sc = load_scenario('paper-vibration')
    per = node_params(sc, mode=mode)
    per['plant_sim'].update({'duration_s': N * sc.dt, 'wait_for_subscribers': 2})
    per['controller']['state_every'] = 1
    for node, params in (extra or {}).items():
        per[node].update(params)
    path = tmp_path / 'graph.yaml'
    path.write_text(to_ros_yaml(per, 'fsm'))
    return path


def _start(procs, params: Path, listener=None, nodes=('vibration', 'controller', 'plant_sim')):
    """Start the nodes, the plant last: once the listener hears the publishers of its other
    topics, so the test's own subscriptions see sample 0 of every topic (the plant itself
    only waits for its readers of `measured`)."""
    exe = {
        'plant_sim': 'fsm-plant-sim',
        'vibration': 'fsm-vibration',
        'controller': 'fsm-controller',
    }
    started = {}
    # When the test stops the plant, it waits for the listener's acknowledgements (LISTEN).
    env = {**os.environ, 'FSM_ACK_WAIT_S': '5'}
    for n in nodes:
        if n == 'plant_sim' and listener is not None:
            others = [t for t in listener.messages if not t.endswith('/measured')]
            listener.wait_for(
                lambda others=others: all(listener.node.count_publishers(t) >= 1 for t in others),
                60,
                'the publishers of the listened topics',
            )
            if 'controller' in started:
                # matched at the controller as well (not only here): its latched mode arrives
                listener.subscribe('/fsm/controller/mode', String, qos_profiles.LATCHED)
                listener.wait_for(
                    lambda: listener.get('/fsm/controller/mode'), 60, 'the latched mode'
                )
        started[n] = procs.start(
            [str(BIN / exe[n]), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(params)],
            name=n,
            env=env,
        )
    return started


def _wait_until_quiet(listener, names: tuple[str, ...], quiet_s: float = 0.5) -> None:
    """Until the listener's counts of `names` have not changed for `quiet_s` (at most 10 s)."""
    last: tuple[int, ...] = ()
    since = time.monotonic()
    deadline = since + 10.0
    while time.monotonic() < deadline:
        counts = tuple(len(listener.get(n)) for n in names)
        if counts != last:
            last, since = counts, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.05)


def _engine(mode: str, n: int, schedule=(), feedforward: str = 'none', hold: str = 'zero'):
    sc = load_scenario('paper-vibration')
    ctl = sc.controller.with_updates({'mode': mode, 'feedforward.mode': feedforward})
    return simulate(
        controller=ctl,
        plant=replace(sc.plant, disturbance_hold=hold),
        n_steps=n,
        seeds=(0,),
        base=base_motion(sc.vibration, dt=sc.dt, n_steps=n, seeds=(0,)),
        schedule=schedule,
    )


@pytest.mark.parametrize(
    ('mode', 'feedforward', 'hold', 'law_engine'),
    [
        ('pid', 'none', 'zero', 'compiled'),
        ('arc', 'none', 'zero', 'compiled'),
        ('arc', 'adaptive', 'linear', 'compiled'),
        ('arc', 'none', 'zero', 'numpy'),
    ],
    ids=['pid', 'arc', 'arc+adaptive-feedforward', 'arc-numpy-step'],
)
def test_lockstep_graph_equals_offline_engine(
    tmp_path: Path, procs, listener, mode: str, feedforward: str, hold: str, law_engine: str
) -> None:
    listener.subscribe('/fsm/measured', Vector3Stamped, LISTEN)
    listener.subscribe('/fsm/command', Vector3Stamped, LISTEN)
    extra = {
        'controller': {'feedforward.mode': feedforward, 'law_engine': law_engine},
        'plant_sim': {'disturbance_hold': hold},
    }
    nodes = _start(procs, _graph_params(tmp_path, mode, extra), listener)
    listener.wait_for(
        lambda: nodes['plant_sim'].poll() is not None, 120, 'the plant to finish its duration'
    )
    assert nodes['plant_sim'].returncode == 0, procs.output(nodes['plant_sim'])
    listener.wait_for(lambda: len(listener.get('/fsm/measured')) >= N + 1, 10, 'all samples')
    meas = listener.get('/fsm/measured')
    stamps = [time_to_ns(m.header.stamp) for m in meas]
    # lock-step: every sample exactly once (re-sent samples are the same stamp)
    uniq = dict(zip(stamps, meas, strict=True))
    assert sorted(uniq) == [round(k * 1e9 / 5000) for k in range(N + 1)]
    y_graph = np.array([vector3_to_array(uniq[s])[1] for s in sorted(uniq)])[:N]
    trace = _engine(mode, N, feedforward=feedforward, hold=hold)
    if feedforward != 'none':
        # the feedforward really acted (not a run that only matched because it was off)
        assert np.sqrt(np.mean(trace.feedforward[N // 2 :] ** 2)) > 1e-3
    y_engine = trace.measured[:, 0, :]
    assert np.max(np.abs(y_graph - y_engine)) <= 1e-9
    # commands by stamp too: a re-sent sample is answered again with the same command
    cmds = {
        time_to_ns(m.header.stamp): vector3_to_array(m)[1] for m in listener.get('/fsm/command')
    }
    u_graph = np.array([cmds[s] for s in sorted(uniq)[:N]])
    assert np.max(np.abs(u_graph - trace.command[:, 0, :])) <= 1e-9
    # the node really ran the compiled step (from the sample it says), or never did
    log = procs.output(nodes['controller'])
    assert ('compiled step in use from sample' in log) == (law_engine == 'compiled'), log


def test_a_reader_that_leaves_in_the_middle_of_a_run_does_not_stall_the_loop(
    tmp_path: Path, procs, listener
) -> None:
    """The vibration source waits for its readers (the plant and a recorder) before the run
    starts; a reader that leaves after that (a recorder stopped or crashed) must not stop the
    plant's supply of base accelerations."""
    listener.subscribe('/fsm/measured', Vector3Stamped, LISTEN)
    listener.subscribe('/fsm/base_accel', AccelStamped, LISTEN)
    n = 5 * N  # seconds of wall time after the reader left: its leaving has been seen
    extra = {'vibration': {'wait_for_subscribers': 2}, 'plant_sim': {'duration_s': n * 2e-4}}
    nodes = _start(procs, _graph_params(tmp_path, 'pid', extra), listener)
    listener.wait_for(lambda: len(listener.get('/fsm/measured')) > 500, 60, 'the graph to run')
    listener.unsubscribe('/fsm/base_accel')
    listener.wait_for(
        lambda: nodes['plant_sim'].poll() is not None, 90, 'the plant to finish its duration'
    )
    assert nodes['plant_sim'].returncode == 0, procs.output(nodes['plant_sim'])
    assert f'simulated {n} samples' in procs.output(nodes['plant_sim'])


def test_a_state_reader_that_matches_late_still_gets_every_state_from_sample_0(
    tmp_path: Path, procs, listener
) -> None:
    """A lossless controller builds every state whoever listens yet: beside a busy process
    its graph can show a recorder most of a second late, and the states of that second must
    still reach the recorder (through the transient-local history)."""
    listener.subscribe('/fsm/measured', Vector3Stamped, LISTEN)
    n = 3 * N  # inside the writer's history (fsm_msgs_py.qos.STREAM_DEPTH)
    nodes = _start(
        procs, _graph_params(tmp_path, 'pid', {'plant_sim': {'duration_s': n * 2e-4}}), listener
    )
    listener.wait_for(lambda: len(listener.get('/fsm/measured')) > 1000, 60, 'the graph to run')
    listener.subscribe('/fsm/controller/state', JointState, LISTEN)
    listener.wait_for(
        lambda: nodes['plant_sim'].poll() is not None, 90, 'the plant to finish its duration'
    )
    assert nodes['plant_sim'].returncode == 0, procs.output(nodes['plant_sim'])
    listener.wait_for(lambda: len(listener.get('/fsm/controller/state')) >= n, 20, 'every state')
    stamps = {time_to_ns(m.header.stamp) for m in listener.get('/fsm/controller/state')}
    missing = [k for k in range(n) if round(k * 1e9 / 5000) not in stamps]
    assert not missing, f'{len(missing)} states never built: {missing[:3]}..{missing[-3:]}'


@pytest.mark.parametrize('busy', [0, 1], indirect=True, ids=['idle', 'beside-1-busy'])
def test_mode_switch_through_fsm_ctl_is_bumpless_at_a_known_sample(
    tmp_path: Path, procs, listener, busy: int
) -> None:
    listener.subscribe('/fsm/controller/state', JointState, LISTEN)
    listener.subscribe('/fsm/measured', Vector3Stamped, LISTEN)
    nodes = _start(
        # Long enough never to end on its own: the test stops the plant once the switch is
        # seen, so how fast this machine runs fsm-ctl cannot decide whether it happens.
        procs,
        _graph_params(tmp_path, 'pid', {'plant_sim': {'duration_s': 1e6 * 2e-4}}),
        listener,
    )
    listener.wait_for(
        lambda: len(listener.get('/fsm/controller/state')) > 300, 60, 'the graph to run'
    )
    ctl = subprocess.run(
        [str(BIN / 'fsm-ctl'), 'mode', 'arc'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert ctl.returncode == 0, ctl.stderr
    # rejected sets: the reason comes back, nothing changes
    for param, value, reason in (
        ('mode', 'bogus', 'unknown mode'),
        ('pid.p', '-1', 'pid.p'),
        ('dob.q_order', '1', 'q_order must be >= 2'),
    ):
        bad = subprocess.run(
            [str(BIN / 'fsm-ctl'), 'set', 'controller', param, value],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert bad.returncode == 1
        assert reason in bad.stderr
    got = subprocess.run(
        [str(BIN / 'fsm-ctl'), 'get', 'controller', 'mode'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert got.stdout.strip() == 'arc'
    got = subprocess.run(
        [str(BIN / 'fsm-ctl'), 'get', 'controller', 'dob.q_order'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert got.stdout.strip() == '2'

    counted = {'states': 0, 'arc': 0}

    def arc_samples() -> int:
        # incremental: decoding every state at each poll would starve the listener's thread
        new = listener.get('/fsm/controller/state')[counted['states'] :]
        counted['states'] += len(new)
        counted['arc'] += sum(msg_to_state(m).mode == 'arc' for m in new)
        return counted['arc']

    listener.wait_for(lambda: arc_samples() > 1000, 120, 'ARC samples after the switch')
    assert procs.stop(nodes['plant_sim']) == 0
    _wait_until_quiet(listener, ('/fsm/controller/state', '/fsm/measured'))
    states = [msg_to_state(m) for m in listener.get('/fsm/controller/state')]
    modes = [s.mode for s in states]
    assert 'arc' in modes
    k_switch = modes.index('arc')
    assert all(m == 'pid' for m in modes[:k_switch])
    assert all(m == 'arc' for m in modes[k_switch:])
    # The same switch at the same sample in the offline engine gives the same run
    meas = {
        time_to_ns(m.header.stamp): vector3_to_array(m)[1] for m in listener.get('/fsm/measured')
    }
    n = min(len(states), len(meas))  # the plant's final sample may come after its last state
    lost = [k for k in range(n) if round(k * 1e9 / 5000) not in meas]
    assert not lost, (
        f'{len(lost)} samples not heard: {lost[:5]}..{lost[-3:]}; {len(states)} states, {len(meas)} measured, last {max(meas)}'
    )
    trace = _engine('pid', n, schedule=[(k_switch, 'arc')])
    y_graph = np.array([meas[round(k * 1e9 / 5000)] for k in range(n)])
    assert np.max(np.abs(y_graph - trace.measured[:, 0, :])) <= 1e-9
    du = np.abs(np.diff(trace.command[:, 0, :], axis=0)).max(axis=1)
    assert du[k_switch - 1] <= np.max(np.delete(du, k_switch - 1))
