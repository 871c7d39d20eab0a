"""The usual deployment on two computers, made here with two network namespaces.

Computer A (the payload) runs the plant, the vibration source and the controller; computer B
runs the recorder: each started with the same `fsm-launch` command and its own `--nodes`. Each namespace has its own address on a veth pair; discovery goes
beyond localhost (`ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET` plus the peer as a static peer)
and Fast DDS uses UDP only (shared memory would bypass the link: both namespaces share
/dev/shm). The lock-step run must equal the offline engine and the bag be complete, also
with 1 % of the packets dropped on the link (nftables, in both namespaces), which the
reliable streams retransmit.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fsm_analysis.engine import base_motion, simulate
from fsm_analysis.scenario import load_scenario
from fsm_bag import open_bag, read_vector3
from fsm_bringup.paramfile import to_ros_yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
N = 10000  # 2 s at 5 kHz: long enough for the cost of the retransmissions to show
DT_NS = 200_000
NET = '10.213.{}.{}'


def _sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture
def link() -> Iterator[tuple[str, str, str, str]]:
    """Two namespaces joined by a veth pair: (ns A, address A, ns B, address B)."""
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.fail('needs root and iproute2 (the test command runs as root here)')
    tag = f'{os.getpid() % 10000}'
    a, b = f'fsmA{tag}', f'fsmB{tag}'
    net = os.getpid() % 200 + 20
    addr_a, addr_b = NET.format(net, 1), NET.format(net, 2)
    try:
        _sh('ip', 'netns', 'add', a)
        _sh('ip', 'netns', 'add', b)
        _sh('ip', 'link', 'add', f'va{tag}', 'type', 'veth', 'peer', 'name', f'vb{tag}')
        for ns, dev, addr in ((a, f'va{tag}', addr_a), (b, f'vb{tag}', addr_b)):
            _sh('ip', 'link', 'set', dev, 'netns', ns)
            _sh('ip', '-n', ns, 'addr', 'add', f'{addr}/24', 'dev', dev)
            _sh('ip', '-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            _sh('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            _sh('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)  # DDS discovery
        yield a, addr_a, b, addr_b
    finally:
        for ns in (a, b):
            subprocess.run(['ip', 'netns', 'del', ns], check=False, capture_output=True)


def _drop(ns: str, percent: int) -> None:
    """Drop `percent` % of the packets a namespace receives (nftables, random)."""
    if shutil.which('nft') is None:
        pytest.fail('needs nftables (the test command installs it: apt-get install nftables)')
    rules = (
        'table inet fsmloss {\n'
        '  chain input {\n'
        '    type filter hook input priority 0; policy accept;\n'
        f'    iifname != "lo" numgen random mod 100 < {percent} counter drop\n'
        '  }\n'
        '}\n'
    )
    subprocess.run(
        ['ip', 'netns', 'exec', ns, 'nft', '-f', '-'],
        input=rules,
        check=True,
        capture_output=True,
        text=True,
        timeout=30,
    )


def _dropped(ns: str) -> int:
    out = subprocess.run(
        ['ip', 'netns', 'exec', ns, 'nft', 'list', 'table', 'inet', 'fsmloss'],
        check=True,
        capture_output=True,
        text=True,
        timeout=30,
    ).stdout
    return int(out.split('counter packets')[1].split()[0])


def _env(peer: str) -> dict[str, str]:
    return {
        **os.environ,
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
        'ROS_STATIC_PEERS': peer,
        'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
        'FSM_ACK_WAIT_S': '20',
    }


def _run(procs, tmp_path: Path, link, name: str) -> tuple[float, Path]:
    """One lock-step run of N samples across the link, started as a user does on two
    computers: the same `fsm-launch` command on each, with its own `--nodes`; (the rate the
    payload's launcher reports, the bag the recorder's launcher checked)."""
    a, addr_a, b, addr_b = link
    sc = load_scenario('paper-vibration')
    user = {
        'plant_sim': {'duration_s': N * sc.dt, 'disturbance_hold': 'zero'},
        'analysis': {'gate_timeout_s': 20.0},
    }
    params = tmp_path / f'{name}.yaml'
    params.write_text(to_ros_yaml(user, 'fsm'))
    bag = tmp_path / name

    def launch(ns: str, peer: str, nodes: str):
        argv = ['ip', 'netns', 'exec', ns, str(BIN / 'fsm-launch'), '--mode', 'arc']
        argv += ['--params', str(params), '--record', str(bag), '--nodes', nodes]
        argv += ['--log-dir', str(tmp_path / f'{name}-{ns}'), '--start-timeout', '120']
        return procs.start(argv, name=f'{name}-{nodes}', env=_env(peer))

    recorder = launch(b, addr_a, 'analysis')
    payload = launch(a, addr_b, 'vibration,controller,plant_sim')
    payload.wait(timeout=300)
    out = procs.output(payload)
    assert payload.returncode == 0, out[-3000:]
    found = re.search(r'lock-step rate ([\d,]+) samples/s \((\d+) samples\)', out)
    assert found, out[-3000:]
    assert int(found.group(2)) == N
    # the recorder's launcher stops on Ctrl-C, drains, and exits 0 only with a complete bag
    assert procs.stop(recorder, signal.SIGINT, timeout=120) == 0, procs.output(recorder)[-3000:]
    assert 'recording: ' not in procs.output(payload)  # the payload host records nothing
    return float(found.group(1).replace(',', '')), bag


def _engine_measured() -> np.ndarray:
    sc = load_scenario('paper-vibration')
    trace = simulate(
        controller=sc.controller.with_updates({'mode': 'arc'}),
        plant=replace(sc.plant, disturbance_hold='zero'),
        n_steps=N,
        seeds=(0,),
        base=base_motion(sc.vibration, dt=sc.dt, n_steps=N, seeds=(0,)),
    )
    return trace.measured[:, 0, :]


def _check(bag: Path, expected: np.ndarray) -> None:
    with open_bag(bag) as b:
        meas = read_vector3(b, '/fsm/measured')
        cmd = read_vector3(b, '/fsm/command')
    stamps, idx = np.unique(meas.stamp_ns, return_index=True)
    assert stamps.tolist() == list(range(0, (N + 1) * DT_NS, DT_NS))  # complete, from 0
    assert set(range(0, N * DT_NS, DT_NS)) <= set(cmd.stamp_ns.tolist())
    y = meas.vector[idx][:N, :2]
    assert np.max(np.abs(y - expected)) <= 1e-9  # lock-step exact across the link


def test_payload_and_recorder_on_two_computers_exact_and_complete_also_with_loss(
    procs, tmp_path, link
) -> None:
    expected = _engine_measured()
    clean_rate, bag = _run(procs, tmp_path, link, 'clean')
    _check(bag, expected)
    a, _, b, _ = link
    _drop(a, 1)
    _drop(b, 1)
    lossy_rate, bag = _run(procs, tmp_path, link, 'lossy')
    _check(bag, expected)
    dropped = _dropped(a) + _dropped(b)
    assert dropped > 0  # the loss really happened, and the reliable streams recovered it
    print(
        f'two namespaces over UDP: {clean_rate:,.0f} samples/s clean, {lossy_rate:,.0f} with 1 % '
        f'loss ({dropped} packets dropped): the retransmissions cost '
        f'{100 * (1 - lossy_rate / clean_rate):.0f} % of the lock-step rate (as fsm-launch reports it)'
    )
