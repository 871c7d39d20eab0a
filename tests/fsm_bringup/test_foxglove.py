"""The Foxglove bridge against a live graph, through the official client library (Node)."""

from __future__ import annotations

import json
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from waiting import wait_for

from fsm_bringup import foxglove_layout
from fsm_bringup.foxglove_bridge import FORWARDED, SAMPLED
from fsm_msgs_py import topics
from fsm_runtime import markers
from fsm_runtime.diagnostics import HARDWARE_IDS

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
CLIENT = Path(__file__).parent / 'foxglove_client'
LAYOUT = Path(__file__).parents[2] / 'fsm_bringup' / 'fsm_bringup' / 'foxglove' / 'fsm.json'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _log(logs: Path, node: str) -> str:
    path = logs / f'{node}.log'
    return path.read_text(errors='replace') if path.exists() else ''


def test_the_official_client_subscribes_decodes_and_tunes_through_the_bridge(
    procs, tmp_path
) -> None:
    node = shutil.which('node')
    assert node is not None, 'node is needed (the test command installs the client: npm ci)'
    assert (CLIENT / 'node_modules' / '@foxglove' / 'ws-protocol').is_dir(), (
        'run the README test command: it installs the pinned client (npm ci)'
    )
    port = _free_port()
    logs = tmp_path / 'logs'
    run = procs.start(
        [str(BIN / 'fsm-launch'), '--foxglove', str(port), '--log-dir', str(logs)], name='launch'
    )
    wait_for(lambda: markers.RUN_STARTED in _log(logs, 'plant_sim'), 60, 'the run to start')
    wait_for(lambda: 'foxglove bridge ready' in _log(logs, 'foxglove_bridge'), 60, 'the bridge')
    client = subprocess.run(
        [node, str(CLIENT / 'client.mjs'), f'ws://127.0.0.1:{port}', '/fsm/controller'],
        capture_output=True,
        text=True,
        timeout=150,
        check=False,
        cwd=CLIENT,
    )
    assert client.returncode == 0, client.stdout[-3000:] + client.stderr[-3000:]
    out = json.loads(client.stdout)
    # every contract topic the bridge serves, as CDR with its ROS 2 schema
    served = {topics.resolve(s.name) for s in (*SAMPLED, *FORWARDED)}
    channels = {c['topic']: c for c in out['channels']}
    assert served <= set(channels)
    assert all(c['encoding'] == 'cdr' for c in channels.values())
    assert channels['/fsm/measured']['schemaName'] == 'geometry_msgs/msg/Vector3Stamped'
    # decoded by @foxglove/rosmsg2-serialization: the fields of the messages
    meas = out['decoded']['/fsm/measured']
    assert meas['first']['header']['frame_id'] == 'fsm_mirror'
    assert abs(meas['first']['vector']['x']) < 1e-3  # rad: a mirror in closed loop
    # log time = the header stamp: simulated time in lock-step (one time base per run)
    stamp = meas['last']['header']['stamp']
    assert int(meas['log_times'][0]) < 10**12  # seconds of simulation, not 1.8e18 wall ns
    assert stamp['sec'] * 10**9 + stamp['nanosec'] >= int(meas['log_times'][-1])
    assert out['decoded']['/fsm/controller/mode']['first']['data'] == 'pid'  # latched
    diag = out['decoded']['/diagnostics']['first']['status'][0]
    assert diag['name'].startswith('/fsm/')
    # the device it speaks for, what a diagnostic_aggregator analyser can group by
    assert diag['hardware_id'] == HARDWARE_IDS[diag['name'].rsplit('/', 1)[1]]
    # parameters: the controller's, read and set through its real parameter service
    assert out['n_all'] > 50
    assert out['value_get'] == pytest.approx(104.7)  # paper-vibration's pid.p
    assert out['value_set'] == pytest.approx(120.5)
    assert out['value_after'] == pytest.approx(120.5)  # the refused values changed nothing
    errors = [s['message'] for s in out['statuses'] if s['level'] == 2]
    assert any(re.search(r'refused pid\.p=-1(\.0)?: pid\.p must be >= 0', m) for m in errors), (
        errors
    )
    assert any('no such parameter: /fsm/controller.no_such_gain' in m for m in errors), errors
    assert any("refused pid.p='fast'" in m and 'type' in m for m in errors), errors
    got = subprocess.run(
        [str(BIN / 'fsm-ctl'), 'get', 'controller', 'pid.p'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert float(got.stdout) == pytest.approx(120.5)  # the node itself holds it
    assert run.poll() is None  # the loop and the bridge kept running
    run.send_signal(signal.SIGINT)
    assert run.wait(timeout=90) == 0, procs.output(run)


def test_the_shipped_layout_is_current_and_only_uses_served_topics() -> None:
    assert LAYOUT.read_text() == foxglove_layout.render(), (
        'regenerate: python -m fsm_bringup.foxglove_layout > fsm_bringup/fsm_bringup/foxglove/fsm.json'
    )
    text = LAYOUT.read_text()
    used = set(re.findall(r'"(/[a-z_/]+)\.[a-z]', text))
    served = {topics.resolve(s.name) for s in (*SAMPLED, *FORWARDED)}
    assert used, 'the layout plots topics'
    assert used <= served, used - served
