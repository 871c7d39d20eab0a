"""fsm-replay: topic selection, timing, loops (pure), bad input, and real replays.

The real replays republish synthetic recordings of offline-engine runs (what a lock-step
recording holds, from sample 0) into the analysis node, and drive a lock-step plant with a
recorded base_accel, paced by the plant's /clock.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from waiting import wait_for

from fsm_analysis.bag_analysis import analyze_bag
from fsm_analysis.engine import Trace, simulate
from fsm_analysis.errors import AnalysisError
from fsm_analysis.metrics import mean_metrics
from fsm_analysis.player import (
    ClockTicker,
    Pacer,
    loop_period_ns,
    messages,
    replay_qos,
    select_topics,
)
from fsm_analysis.player_node import main
from fsm_analysis.scenario import load_scenario
from fsm_analysis.synthetic import write_trace_bag
from fsm_bag import BagWriter, BagWriterOptions, open_bag, read_vector3
from fsm_bag.stored_qos import Durability, QosProfile, Reliability
from fsm_bringup.paramfile import node_params, to_ros_yaml
from fsm_msgs_py.cdr import encode_vector3_stamped, header_stamp, shift_stamp
from fsm_vibration import Coupling, VibrationSource

BIN = Path(sys.executable).parent
ENV = dict(os.environ)
DT_NS = 200_000


@pytest.fixture(scope='module')
def recorded(tmp_path_factory) -> tuple[Path, Trace, np.ndarray]:
    """A 1.6 s vibration run (PID, seed 0) as a lock-step recording, from sample 0."""
    sc = load_scenario('paper-vibration')
    n = 8000
    accel = VibrationSource(config=sc.vibration, dt=sc.dt, n_axes=2).generate(n).mirror
    dist = Coupling(gain=sc.plant.coupling).disturbance(accel)[:, None, :]
    trace = simulate(
        controller=sc.controller, plant=sc.plant, n_steps=n, seeds=[0], disturbance=dist
    )
    path = write_trace_bag(
        tmp_path_factory.mktemp('replay') / 'run', trace, accel=accel, clock_every=10
    )
    return path, trace, accel


# -- pure ------------------------------------------------------------------------------------


def test_default_selection_skips_session_bookkeeping(recorded, tmp_path) -> None:
    path, _, _ = recorded
    with open_bag(path) as bag:
        names = [t.name for t in select_topics(bag)]
        assert '/clock' in names
        assert '/fsm/measured' in names
        assert '/clock' not in [t.name for t in select_topics(bag, clock=True)]
        chosen = select_topics(bag, ['base_accel', '/fsm/measured'])
        assert [t.name for t in chosen] == ['/fsm/base_accel', '/fsm/measured']
        assert all(t.stamped for t in chosen)
        assert not next(t for t in select_topics(bag) if t.name == '/fsm/controller/mode').stamped
        with pytest.raises(AnalysisError, match='not in the bag: /fsm/nothing'):
            select_topics(bag, ['nothing'])
        with pytest.raises(AnalysisError, match='--clock'):
            select_topics(bag, ['/clock'], clock=True)
    with BagWriter(tmp_path / 'b', options=BagWriterOptions(fsync=False)) as w:
        w.add_topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
        w.add_topic('/fsm/measured', 'geometry_msgs/msg/Vector3Stamped')
    with open_bag(tmp_path / 'b') as bag, pytest.raises(AnalysisError, match='no messages'):
        select_topics(bag)


def test_replay_qos_follows_the_recording() -> None:
    assert replay_qos([]).reliability == Reliability.RELIABLE
    assert (
        replay_qos([QosProfile(reliability=Reliability.BEST_EFFORT)]).reliability
        == Reliability.BEST_EFFORT
    )
    latched = replay_qos([QosProfile(depth=1, durability=Durability.TRANSIENT_LOCAL)])
    assert (latched.durability, latched.depth) == (Durability.TRANSIENT_LOCAL, 1)
    # a transient-local stream of samples (the contract's) keeps its history
    durable = QosProfile(durability=Durability.TRANSIENT_LOCAL)
    stream = replay_qos([durable, durable], 20_000, stamped=True)
    assert (stream.durability, stream.depth) == (Durability.TRANSIENT_LOCAL, 20_000)
    assert replay_qos([], 20_000).depth == 20_000
    assert replay_qos([], 10**9).depth == 50_000


def test_stamps_are_shifted_and_loops_move_forward(recorded) -> None:
    path, _, _ = recorded
    data = encode_vector3_stamped([1_999_999_999], [[1.0, 2.0]])[0]
    moved = shift_stamp(data, 1)
    assert header_stamp(moved) == 2_000_000_000
    assert moved[12:] == data[12:]
    with open_bag(path) as bag:
        chosen = select_topics(bag, ['measured', 'controller/mode'])
        period = loop_period_ns(bag, [t.name for t in chosen])
        assert period > bag.duration_ns
        items = []
        for item in messages(bag, chosen, loop=True):
            items.append(item)
            if len(items) == 2 * (8000 + 1) + 3:
                break
    first, second = items[:8001], items[8001 : 2 * 8001]
    assert [i.loop for i in first] == [0] * 8001
    assert [i.loop for i in second] == [1] * 8001
    meas1 = [i for i in first if i.topic == '/fsm/measured']
    meas2 = [i for i in second if i.topic == '/fsm/measured']
    assert meas2[0].key_ns - meas1[0].key_ns == period
    assert header_stamp(meas2[5].data) == header_stamp(meas1[5].data) + period
    assert meas2[0].key_ns > meas1[-1].key_ns
    mode = [i for i in first if i.topic == '/fsm/controller/mode']
    assert mode[0].key_ns == mode[0].bag_time_ns  # not stamped: keyed by bag time


def test_pacer_and_clock_ticker() -> None:
    pacer = Pacer(2.0, first_bag_ns=10**9, wall_start=100.0)
    assert pacer.due(10**9) == 100.0
    assert pacer.due(2 * 10**9) == pytest.approx(100.5)
    assert Pacer(0.0, 0, 5.0).due(10**12) == 5.0
    with pytest.raises(AnalysisError):
        Pacer(-1.0, 0, 0.0)
    ticker = ClockTicker(10)
    assert [t for t in range(0, 40, 3) if ticker.tick(t)] == [0, 12, 24, 36]
    with pytest.raises(AnalysisError):
        ClockTicker(0)


# -- bad input -------------------------------------------------------------------------------


def _bad(args: list[str], capsys) -> tuple[int, str]:
    code = main(args)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert 'Traceback' not in err
    assert lines[0].startswith('fsm-replay: error: ')
    return code, lines[0]


def test_bad_input_is_one_line_and_nonzero(recorded, tmp_path, capsys) -> None:
    path, _, _ = recorded
    assert _bad([str(tmp_path / 'missing')], capsys)[0] == 1
    foreign = tmp_path / 'x.mcap'
    foreign.write_bytes(b'\x89PNG not a bag at all' * 20)
    assert _bad([str(foreign)], capsys)[0] == 1
    truncated = tmp_path / 'truncated'
    shutil.copytree(path, truncated)
    (file,) = truncated.glob('*.mcap')
    with open(file, 'r+b') as handle:
        handle.truncate(file.stat().st_size // 3)
    code, line = _bad([str(truncated)], capsys)
    assert code == 1
    assert 'fsm-bag recover' in line
    code, line = _bad([str(path), '--topics', 'nope'], capsys)
    assert code == 1
    assert '/fsm/nope' in line
    assert _bad([str(path), '--rate', '-2'], capsys)[0] == 2
    assert _bad([str(path), '--clock', '--follow-clock'], capsys)[0] == 2
    assert _bad([], capsys)[0] == 2


def test_console_script_bad_input(procs, tmp_path) -> None:
    proc = procs.start([str(BIN / 'fsm-replay'), str(tmp_path / 'nothing')], name='replay')
    assert proc.wait(timeout=60) == 1
    out = procs.output(proc)
    assert out.strip().startswith('fsm-replay: error: no such bag')
    assert 'Traceback' not in out


# -- real replays ----------------------------------------------------------------------------


def _recorder(procs, bag: Path, *params: str) -> Any:
    argv = [
        str(BIN / 'fsm-analysis-node'),
        '--ros-args',
        '-r',
        '__ns:=/fsm',
        '-p',
        f'output:={bag}',
    ]
    for p in params:
        argv += ['-p', p]
    rec = procs.start(argv, name='recorder', env=ENV)
    wait_for(
        lambda: 'analysis ready' in procs.output(rec) or rec.poll() is not None, 60, 'recorder'
    )
    assert rec.poll() is None, procs.output(rec)
    return rec


@pytest.mark.ros
@pytest.mark.slow
def test_replay_with_clock_is_reanalyzed_live_identically(procs, recorded, tmp_path) -> None:
    """Replayed with /clock into the analysis node on simulated time: the same bag content.

    A full 5 kHz recording is ~20k messages/s; one DDS publish costs ~20 us here, so on a
    loaded 2-core machine the replay may run slower than recorded, never faster.
    """
    path, _, _ = recorded
    out = tmp_path / 'again'
    rec = _recorder(procs, out, 'use_sim_time:=true', "gate_topic:=''")
    rep = procs.start(
        [
            str(BIN / 'fsm-replay'),
            str(path),
            '--rate',
            '1',
            '--clock',
            '--wait-for-subscribers',
            '1',
        ],
        name='replay',
        env=ENV,
    )
    assert rep.wait(timeout=120) == 0, procs.output(rep)
    log = procs.output(rep)
    wall = float(re.search(r'replayed \d+ messages in ([\d.]+) s', log).group(1))
    assert wall >= 0.9 * 1.6, log  # 1.6 s of bag at rate 1: never faster than recorded
    time.sleep(0.5)
    assert procs.stop(rec) == 0, procs.output(rec)
    with open_bag(path) as a, open_bag(out) as b:
        for name in (
            '/fsm/measured',
            '/fsm/command',
            '/fsm/controller/state',
            '/fsm/base_accel',
            '/fsm/controller/mode',
        ):
            assert b.topics[name].count == a.topics[name].count, name
            assert b.topic_data(name)[1] == a.topic_data(name)[1], name  # the same bytes
        # bag time came from the replayed /clock (simulated seconds, not the system clock);
        # a sample DDS had to repair arrives late, so only the range is checked
        m = read_vector3(b, '/fsm/measured')
        assert m.log_time_ns.max() < 10 * 10**9
        assert m.log_time_ns.max() >= m.stamp_ns.max() - 500_000_000
    assert analyze_bag(out, settle_s=0.3).tables() == analyze_bag(path, settle_s=0.3).tables()


@pytest.mark.ros
@pytest.mark.slow
def test_loop_keeps_time_moving_and_sigint_ends_cleanly(procs, recorded, tmp_path) -> None:
    path, _, _ = recorded
    out = tmp_path / 'loops'
    rec = _recorder(procs, out, 'topics:=[measured]', 'analysis:=false', "gate_topic:=''")
    rep = procs.start(
        [
            str(BIN / 'fsm-replay'),
            str(path),
            '--rate',
            '4',
            '--loop',
            '--topics',
            'measured',
            '--wait-for-subscribers',
            '1',
        ],
        name='replay',
        env=ENV,
    )
    # (discovery can take seconds on a loaded machine: wait until it publishes)
    wait_for(
        lambda: rep.poll() is not None or 'publishing after' in procs.output(rep),
        60,
        'replay start',
    )
    # one pass is 0.4 s at rate 4; wait for the third to start, however slow the machine is
    wait_for(
        lambda: rep.poll() is not None or 'loop pass 3 starts' in procs.output(rep),
        60,
        'three loop passes',
    )
    assert rep.poll() is None, procs.output(rep)
    assert procs.stop(rep, signal.SIGINT) == 0, procs.output(rep)
    time.sleep(0.3)
    assert procs.stop(rec) == 0
    with open_bag(out) as b:
        assert '/fsm/measured' in b.topics, procs.output(rec) + procs.output(rep)
        stamps = read_vector3(b, '/fsm/measured').stamp_ns
    assert stamps.size > 8001  # more than one pass
    assert np.all(np.diff(stamps) > 0)  # the second pass continues, it does not restart


@pytest.mark.ros
@pytest.mark.slow
def test_recorded_vibration_drives_a_new_lockstep_comparison(procs, recorded, tmp_path) -> None:
    """base_accel of a recorded PID run drives a lock-step ARC run, paced by the plant's /clock.

    The result equals the offline engine fed with the same acceleration.
    """
    path, _, accel = recorded
    seconds, settle = 1.0, 0.3
    sc = load_scenario('paper-vibration')
    per_node = node_params(sc, mode='arc')
    per_node['plant_sim'].update({'duration_s': seconds, 'wait_for_subscribers': 2})
    params = tmp_path / 'params.yaml'
    params.write_text(to_ros_yaml(per_node, 'fsm'))

    def node(exe: str, *extra: str) -> list[str]:
        argv = [str(BIN / exe), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(params)]
        for e in extra:
            argv += ['-p', e]
        return argv

    plant = procs.start(node('fsm-plant-sim'), name='plant', env=ENV)
    ctl = procs.start(node('fsm-controller'), name='controller', env=ENV)
    rep = procs.start(
        [str(BIN / 'fsm-replay'), str(path), '--topics', 'base_accel', '--follow-clock', '0.05'],
        name='replay',
        env=ENV,
    )
    for proc, word in ((plant, 'plant ready'), (ctl, 'controller ready'), (rep, 'replaying')):
        wait_for(lambda p=proc, w=word: w in procs.output(p) or p.poll() is not None, 90, word)
        assert proc.poll() is None, procs.output(proc)
    out = tmp_path / 'arc'
    rec = procs.start(
        node('fsm-analysis-node', 'use_sim_time:=true', f'output:={out}'), name='recorder', env=ENV
    )
    assert plant.wait(timeout=180) == 0, procs.output(plant)
    time.sleep(0.5)
    for p in (ctl, rep, rec):
        assert procs.stop(p) == 0, procs.output(p)
    result = analyze_bag(out, settle_s=settle)
    assert [(s.condition, s.mode) for s in result.segments] == [('vibration', 'arc')]

    n = round(seconds / sc.dt)
    dist = Coupling(gain=sc.plant.coupling).disturbance(accel[:n])[:, None, :]
    trace = simulate(
        controller=replace(sc.controller, mode='arc'),
        plant=sc.plant,
        n_steps=n,
        seeds=[0],
        disturbance=dist,
    )
    e = trace.error[round(settle / sc.dt) :, 0, :]
    want = mean_metrics([e[:, 0], e[:, 1]]).scaled(1e6)
    got = result.case('vibration', 'arc').metrics
    assert got.rms == pytest.approx(want.rms, rel=0.01)
    assert got.max == pytest.approx(want.max, rel=0.01)
    assert got.mean == pytest.approx(want.mean, rel=0.01)
