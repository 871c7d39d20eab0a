"""`fsm-demo --quick` from the installed entry point: the whole suite end to end."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent


def _our_processes() -> list[str]:
    """Processes of this test session's ROS domain still alive (fsm nodes)."""
    mine = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'.encode()
    left = []
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            env = (proc / 'environ').read_bytes()
            cmd = (proc / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if mine in env.split(b'\0') and 'fsm-' in cmd:
            left.append(cmd)
    return left


@pytest.mark.parametrize('busy', [0, 1], indirect=True, ids=['idle', 'beside-1-busy'])
def test_quick_demo_runs_the_paper_experiment_through_the_graph(
    tmp_path: Path, procs, busy: int
) -> None:
    out = tmp_path / 'demo'
    js = tmp_path / 'demo.json'
    proc = procs.start(
        [str(BIN / 'fsm-demo'), '--quick', '--out', str(out), '--json', str(js)], name='demo'
    )
    proc.wait(timeout=300)
    log = procs.output(proc)
    assert proc.returncode == 0, log[-3000:]
    assert 'Table 2: static conditions' in log
    assert 'Table 3: vibration conditions' in log
    doc = json.loads(js.read_text())
    for cond in ('static', 'vibration'):
        for mode in ('pid', 'dob', 'arc'):
            row = doc['tables'][cond][mode]
            assert 0 < row['mean'] < row['rms'] < row['max']
    # the ROS graph reproduced the offline engine on the same schedule
    assert doc['replica']['max_error_difference_rad'] <= 1e-9
    assert [s['mode'] for s in doc['replica']['switches']] == [
        'dob',
        'arc',
        'pid',
        'dob',
        'arc',
        'arc+adaptive',
    ]
    # the feedforward segment: ARC with the adaptive filter from zero weights, far below ARC
    ff = doc['tables']['vibration']['arc+adaptive']
    assert ff['rms'] < doc['tables']['vibration']['arc']['rms'] / 5
    assert ff['rms'] > doc['tables']['static']['arc']['rms']  # never below the static floor
    # vibration raises the error well above the sensor noise in every mode
    for mode in ('pid', 'dob', 'arc'):
        assert doc['tables']['vibration'][mode]['rms'] > 10 * doc['tables']['static'][mode]['rms']
    report = (out / 'report.md').read_text()
    assert 'Table 3' in report
    assert 'replica' in report.lower()
    # the bag, read by two independent readers
    bag = Path(doc['bag'])
    assert (bag / 'metadata.yaml').is_file()
    counts: dict[str, int] = {}
    first_x: list[float] = []
    for f in sorted(bag.glob('*.mcap')):
        with f.open('rb') as fh:
            for _, channel, _, msg in make_reader(
                fh, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                if channel.topic == '/fsm/measured' and len(first_x) < 50:
                    first_x.append(msg.vector.x)
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in ('/fsm/measured', '/fsm/command')]
        other = {c.topic: 0 for c in conns}
        x2: list[float] = []
        for conn, _, raw in reader.messages(connections=conns):
            other[conn.topic] += 1
            if conn.topic == '/fsm/measured' and len(x2) < 50:
                x2.append(reader.deserialize(raw, conn.msgtype).vector.x)
    for topic in ('/fsm/measured', '/fsm/command'):
        assert counts[topic] == other[topic] > 10000
    assert np.array_equal(first_x, x2)
    assert counts['/fsm/measured'] >= doc['samples']  # re-sent samples are recorded twice
    assert _our_processes() == []
