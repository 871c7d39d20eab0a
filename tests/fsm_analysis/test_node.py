"""The analysis node on real processes and real DDS: recording, no loss, SIGKILL, discovery.

The lock-step run (2 s of simulated time at 5 kHz, paper-vibration, PID, seed 0) is started
once and shared: plant (wait_for_subscribers:=2), controller and vibration source first, the
recorder last. That order matters: the vibration source publishes its first block as soon as
anyone subscribes to base_accel, so a recorder subscribing first could take it before the
plant has matched (the plant would then wait forever for sample 0). The recorder's gate
(measured subscribed last, once every other subscription heard its publishers) makes the
plant start only when the recorder hears everything, and the streams' transient-local
history hands over what a writer sent before it matched the recorder (discovery is
two-sided), so `measured`, `command`, `controller/state` and `base_accel` are complete from
sample 0.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from waiting import wait_for

from fsm_analysis.bag_analysis import analyze_bag
from fsm_analysis.experiment import run_experiment
from fsm_analysis.scenario import load_scenario
from fsm_bag import open_bag, read_accel, read_controller_state, read_vector3
from fsm_bag.messages import decode_message
from fsm_bag.stored_qos import Reliability
from fsm_bringup.paramfile import node_params, to_ros_yaml

pytestmark = [
    pytest.mark.ros,
    pytest.mark.slow,
    pytest.mark.filterwarnings('ignore::DeprecationWarning:lark.*'),
]

BIN = Path(sys.executable).parent
HERE = Path(__file__).parent
PUBLISHER = HERE / 'stream_publisher.py'
DURATION_S = 2.0
RATE = 5000.0
DT_NS = 200_000
SETTLE_S = 0.5
ENV = dict(os.environ)


def _kit() -> ModuleType:
    """The three independent readers of the bag tests (tests/fsm_bag/conftest.py)."""
    spec = importlib.util.spec_from_file_location(
        'fsm_bag_readers', HERE.parent / 'fsm_bag' / 'conftest.py'
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


KIT = _kit()


def recorder_argv(bag: Path, *overrides: str) -> list[str]:
    """fsm-analysis-node under /fsm recording to `bag`, with `-p` overrides."""
    argv = [str(BIN / 'fsm-analysis-node'), '--ros-args', '-r', '__ns:=/fsm']
    for o in (f'output:={bag}', *overrides):
        argv += ['-p', o]
    return argv


def node_argv(exe: str, params: Path, *overrides: str) -> list[str]:
    argv = [str(BIN / exe), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(params)]
    for o in overrides:
        argv += ['-p', o]
    return argv


def _missing(got: set[int], expected: set[int], logs: dict[str, str]) -> str:
    """What a failed completeness check lacks, with the run's logs (the sets are too long)."""
    lost = sorted(expected - got)
    extra = sorted(got - expected)
    head = (
        f'{len(lost)} missing (first {lost[:5]}, last {lost[-3:]}), {len(extra)} extra {extra[:5]}'
    )
    return '\n'.join([head, *(f'--- {name}\n{text[-4000:]}' for name, text in logs.items())])


def read_accel_stamps(bag_path: Path) -> np.ndarray:
    with open_bag(bag_path) as bag:
        return read_accel(bag, '/fsm/base_accel').stamp_ns


def _ordered(items: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
    """Messages by log time; ties (simulated time moves in /clock steps) by content."""
    return sorted(items, key=lambda m: (m[0], repr(m[1])))


@dataclass(frozen=True)
class LockstepRun:
    bag: Path
    samples: int
    logs: dict[str, str]


_CACHE: dict[str, Any] = {}


def _run_lockstep(procs: Any, folder: Path) -> LockstepRun:
    scenario = load_scenario('paper-vibration')
    per_node = node_params(scenario, mode='pid')
    per_node['plant_sim'].update({'duration_s': DURATION_S, 'wait_for_subscribers': 2})
    params = folder / 'params.yaml'
    params.write_text(to_ros_yaml(per_node, 'fsm'))
    bag = folder / 'bag'
    plant = procs.start(node_argv('fsm-plant-sim', params), name='plant', env=ENV)
    ctl = procs.start(node_argv('fsm-controller', params), name='controller', env=ENV)
    vib = procs.start(node_argv('fsm-vibration', params), name='vibration', env=ENV)
    for proc, word in ((plant, 'plant ready'), (ctl, 'controller ready'), (vib, 'vibration ready')):
        wait_for(lambda p=proc, w=word: w in procs.output(p) or p.poll() is not None, 90, word)
        assert proc.poll() is None, procs.output(proc)
    topics = '[measured, reference, command, base_accel, controller/state, controller/mode, /clock, /parameter_events, /diagnostics, analysis/error_stats, analysis/error_asd]'
    rec = procs.start(
        node_argv(
            'fsm-analysis-node',
            params,
            'use_sim_time:=true',
            f'output:={bag}',
            f'topics:={topics}',
            'publish_rate_hz:=4.0',
        ),
        name='analysis',
        env=ENV,
    )
    plant.wait(timeout=180)
    assert plant.returncode == 0, procs.output(plant)
    time.sleep(1.0)  # the recorder takes what is still in flight
    codes = {
        name: procs.stop(p)
        for name, p in (('controller', ctl), ('vibration', vib), ('analysis', rec))
    }
    logs = {
        name: procs.output(p)
        for name, p in (
            ('plant', plant),
            ('controller', ctl),
            ('vibration', vib),
            ('analysis', rec),
        )
    }
    assert codes == {'controller': 0, 'vibration': 0, 'analysis': 0}, logs['analysis']
    match = re.search(r'simulated (\d+) samples', logs['plant'])
    assert match, logs['plant']
    return LockstepRun(bag=bag, samples=int(match.group(1)), logs=logs)


@pytest.fixture
def lockstep(procs, tmp_path_factory) -> LockstepRun:
    """One lock-step run per session (its processes end inside the first test using it)."""
    if 'error' in _CACHE:
        pytest.fail(f'the lock-step run failed earlier: {_CACHE["error"]}')
    if 'run' not in _CACHE:
        try:
            _CACHE['run'] = _run_lockstep(procs, tmp_path_factory.mktemp('lockstep'))
        except BaseException as exc:
            _CACHE['error'] = repr(exc)[:2000]
            raise
    return _CACHE['run']


# -- the shared lock-step run ------------------------------------------------------------------


def test_three_independent_readers_agree(lockstep) -> None:
    by_rosbags, rosbags_counts = KIT.read_rosbags(lockstep.bag)
    by_mcap, mcap_counts = KIT.read_mcap(lockstep.bag)
    by_rclpy = KIT.read_rclpy(lockstep.bag)
    with open_bag(lockstep.bag) as bag:
        counts = {name: info.count for name, info in bag.topics.items()}
        meta = bag.metadata
        assert meta is not None
        assert {t.name: t.message_count for t in meta.topics} == counts
    assert rosbags_counts == counts
    assert mcap_counts == counts
    assert {t: len(v) for t, v in by_rclpy.items()} == counts
    for topic in counts:
        want = _ordered(by_rclpy[topic])
        assert _ordered(by_mcap[topic]) == want, topic
        assert _ordered(by_rosbags[topic]) == want, topic
    # the suite's topics are all there, with the QoS their publishers offered
    for name in (
        '/fsm/measured',
        '/fsm/command',
        '/fsm/controller/state',
        '/fsm/base_accel',
        '/clock',
    ):
        assert counts[name] > 0, name
    with open_bag(lockstep.bag) as bag:
        assert bag.topics['/fsm/controller/mode'].qos[0].durability == 'transient_local'
        assert bag.topics['/fsm/measured'].qos[0].reliability == Reliability.RELIABLE


def test_no_sample_is_lost_at_5_khz(lockstep) -> None:
    n = lockstep.samples
    assert n == round(DURATION_S * RATE)
    expected = set(range(0, (n + 1) * DT_NS, DT_NS))  # samples 0..n: n steps and the final state
    with open_bag(lockstep.bag) as bag:
        measured = read_vector3(bag, '/fsm/measured')
        command = read_vector3(bag, '/fsm/command')
        state_stamps = [
            int.from_bytes(d[4:8], 'little') * 10**9 + int.from_bytes(d[8:12], 'little')
            for d in bag.topic_data('/fsm/controller/state')[1]
        ]
        diag = [
            decode_message(d, 'diagnostic_msgs/msg/DiagnosticArray')
            for d in bag.topic_data('/diagnostics')[1]
        ]
    got = set(measured.stamp_ns.tolist())
    assert got == expected, _missing(got, expected, lockstep.logs)
    in_run = {s for s in command.stamp_ns.tolist() if s <= n * DT_NS}  # (+ the watchdog's 0 V)
    assert in_run == expected, _missing(in_run, expected, lockstep.logs)
    assert set(state_stamps) == expected, _missing(set(state_stamps), expected, lockstep.logs)
    accel = set(read_accel_stamps(lockstep.bag).tolist())
    assert expected <= accel, _missing(accel & expected, expected, lockstep.logs)
    # every message is there once, except samples the plant re-sent (same stamp)
    resends = 0
    for array in diag:
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == '/fsm/plant_sim' and 'resends' in values:
                resends = max(resends, int(values['resends']))
                assert int(values['samples']) <= n
            if status.name == '/fsm/analysis':
                assert values['dropped'] == '0'
    assert len(measured) - len(expected) <= resends + 1
    assert len(measured) >= len(expected)


def test_fsm_analyze_equals_the_offline_engine(lockstep) -> None:
    """Same scenario, seed and mode: the lock-step graph and the engine compute the same run.

    Both discard the first SETTLE_S (the loop's start-up). The bag also holds the final state
    the plant publishes after its last step (sample n), which the engine does not return:
    one sample in 7500, hence 'nearly identical' rather than equal.
    """
    result = analyze_bag(lockstep.bag, settle_s=SETTLE_S)
    assert [(s.condition, s.mode) for s in result.segments] == [('vibration', 'pid')]
    sc = load_scenario('paper-vibration').with_(duration_s=DURATION_S, settle_s=SETTLE_S)
    engine = run_experiment([sc], modes=['pid'], seeds=[0], jobs=1).tables()
    got = result.tables()
    for metric in ('max', 'mean', 'rms'):
        assert got['vibration']['pid'][metric] == pytest.approx(
            engine['vibration']['pid'][metric], rel=0.01
        ), metric
    # in practice they agree to the last sample's weight
    assert got['vibration']['pid']['rms'] == pytest.approx(
        engine['vibration']['pid']['rms'], rel=1e-3
    )


def test_parseval_on_the_analyzed_segment(lockstep) -> None:
    case = analyze_bag(lockstep.bag, settle_s=SETTLE_S).case('vibration', 'pid')
    time_rms = math.sqrt(float(np.mean([np.mean(r * r) for r in case.records]))) * 1e6
    assert case.cumulative_rms_top == pytest.approx(time_rms, rel=0.01)
    assert case.peaks(1)[0] < 100.0


def test_every_header_stamp_of_a_lockstep_bag_is_simulated_time(lockstep) -> None:
    """One time base per bag: in lock-step every node stamps with simulated time, so each
    publisher's header stamps only move forward and stay within the run (Foxglove orders and
    plots by header stamp). The vibration source runs `lead_s` (50 ms) ahead of the plant."""
    from fsm_bag.messages import decode_message

    with open_bag(lockstep.bag) as bag:
        last = int(read_vector3(bag, '/fsm/measured').stamp_ns.max())
        lead = 50_000_000
        per_publisher: dict[str, list[int]] = {}
        for topic in ('/fsm/measured', '/fsm/command', '/fsm/base_accel'):
            info = bag.topics[topic]
            series = read_accel(bag, topic) if 'Accel' in info.msgtype else read_vector3(bag, topic)
            per_publisher[topic] = series.stamp_ns.tolist()
        per_publisher['/fsm/controller/state'] = read_controller_state(
            bag, '/fsm/controller/state'
        ).stamp_ns.tolist()
        _times, data = bag.topic_data('/diagnostics')
        for raw in data:
            arr = decode_message(raw, 'diagnostic_msgs/msg/DiagnosticArray')
            stamp = arr.header.stamp.sec * 1_000_000_000 + arr.header.stamp.nanosec
            for status in arr.status:
                per_publisher.setdefault(status.name, []).append(stamp)
    names = {n for n in per_publisher if n.startswith('/fsm/') and n.count('/') == 2}
    assert {'/fsm/plant_sim', '/fsm/controller', '/fsm/vibration', '/fsm/analysis'} <= names
    for name, stamps in per_publisher.items():
        assert stamps, name
        # A stamp seen before is a re-send (the vibration source sends its lead again when
        # the plant repeats a sample it waits on): drop those, the rest only moves forward.
        seen: set[int] = set()
        first = [t for t in stamps if not (t in seen or seen.add(t))]  # type: ignore[func-returns-value]
        assert all(b > a for a, b in itertools.pairwise(first)), (
            f'{name}: stamps go back: {[(a, b) for a, b in itertools.pairwise(first) if b <= a][:3]}'
        )
        top = last + (lead if name in ('/fsm/base_accel', '/fsm/vibration') else 0)
        assert min(stamps) >= 0, (name, min(stamps))
        assert max(stamps) <= top, (name, max(stamps), top)


def test_live_statistics_are_published_and_recorded(lockstep) -> None:
    with open_bag(lockstep.bag) as bag:
        stats = [
            deserialize_message(d, Float64MultiArray)
            for d in bag.topic_data('/fsm/analysis/error_stats')[1]
        ]
        asd = [
            deserialize_message(d, Float64MultiArray)
            for d in bag.topic_data('/fsm/analysis/error_asd')[1]
        ]
        measured = read_vector3(bag, '/fsm/measured')
    assert len(stats) >= 4
    assert len(asd) >= 4
    e = -measured.vector[measured.stamp_ns >= round(SETTLE_S * 1e9), :2]
    overall_rms = np.sqrt(np.mean(e * e, axis=0))
    for msg in stats[-3:]:
        assert [d.size for d in msg.layout.dim] == [2, 3]
        m = np.asarray(msg.data).reshape(2, 3)
        assert np.all(m[:, 0] <= np.abs(measured.vector[:, :2]).max(axis=0) + 1e-12)
        assert np.all(m[:, 2] > 0.5 * overall_rms)
        assert np.all(m[:, 2] < 2.0 * overall_rms)
    last = asd[-1]
    rows, cols = (d.size for d in last.layout.dim)
    assert rows == 3
    a = np.asarray(last.data).reshape(rows, cols)
    assert a[0, 0] == 0.0
    assert a[0, -1] == pytest.approx(RATE / 2)
    assert 'analysis ready: recording' in lockstep.logs['analysis']
    assert 'bag closed' in lockstep.logs['analysis']


LOG_TIME = re.compile(r'\[(\d+\.\d+)\] \[fsm\.plant_sim\]: (.*)')


def _plant_wall_times(log: str) -> dict[str, float]:
    """Wall times of the plant's start and stop lines (its rclpy log stamps)."""
    out = {}
    for stamp, text in LOG_TIME.findall(log):
        if text.startswith('graph complete: starting'):
            out['start'] = float(stamp)
        elif text.startswith('plant stopped'):
            out['stop'] = float(stamp)
    return out


@pytest.mark.parametrize('busy', [0, 1], indirect=True, ids=['idle', 'beside-1-busy'])
def test_fsm_launch_record(procs, tmp_path, busy: int) -> None:
    """The product path: `fsm-launch --duration 1 --record` exits 0 only with a complete bag.

    The duration counts from the plant's first sample, not from spawning (the recorder and
    the vibration source are still importing then); every topic is in the bag from sample 0
    to the run's end, the recorder reports nothing missing, and the launcher says so.
    """
    bag = tmp_path / 'bag'
    logs_dir = tmp_path / 'logs'
    launch = procs.start(
        [
            str(BIN / 'fsm-launch'),
            '--record',
            str(bag),
            '--log-dir',
            str(logs_dir),
            '--duration',
            '1',
        ],
        name='launch',
        env=ENV,
    )
    assert launch.wait(timeout=150) == 0, procs.output(launch)
    out = procs.output(launch)
    logs = {f.stem: f.read_text() for f in sorted(logs_dir.glob('*.log'))}
    assert f'bag {bag}:' in out, out
    assert ', complete' in out, out
    assert 'missing' in out
    assert ' 0 missing' not in out
    assert 'bag closed' in logs['analysis'], logs['analysis']
    wall = _plant_wall_times(logs['plant_sim'])
    assert wall['stop'] - wall['start'] >= 1.0, wall
    with open_bag(bag) as b:  # complete, no recovery needed
        stamps = read_vector3(b, '/fsm/measured').stamp_ns
        commands = read_vector3(b, '/fsm/command').stamp_ns
        states = read_controller_state(b, '/fsm/controller/state').stamp_ns
        accel = read_accel(b, '/fsm/base_accel').stamp_ns
        custom = b.metadata.custom_data if b.metadata is not None else {}
    assert custom.get('missing:/fsm/measured') == '0', custom
    assert all(v == '0' for k, v in custom.items() if k.startswith('missing:')), custom
    last = int(stamps.max())
    expected = set(range(0, last + DT_NS, DT_NS))
    assert len(expected) > 300  # a run of 1 s, at any rate the machine allows
    assert set(np.unique(stamps).tolist()) == expected, _missing(
        set(stamps.tolist()), expected, logs
    )
    # the plant's final state has no command: every other sample was answered and recorded
    answered = expected - {last}
    for name, got in (('command', commands), ('controller/state', states)):
        got_set = set(got.tolist())
        assert answered <= got_set, f'{name}: ' + _missing(got_set, answered, logs)
    assert answered <= set(accel.tolist()), _missing(set(accel.tolist()), answered, logs)
    result = analyze_bag(bag, settle_s=0.02)
    assert [(s.condition, s.mode) for s in result.segments] == [('vibration', 'pid')]


# -- SIGKILL -----------------------------------------------------------------------------------

DURABLE = re.compile(r'recorded (\d+) messages \((\d+) on disk\)')
PUBLISHED = re.compile(r'PUBLISHED (\d+)')


def test_sigkill_loses_at_most_the_last_flush_interval(procs, tmp_path) -> None:
    bag = tmp_path / 'killed'
    rate, interval = 2000.0, 0.25
    rec = procs.start(
        recorder_argv(
            bag, 'topics:=[measured, command]', f'flush_interval_s:={interval}', 'log_period_s:=0.1'
        ),
        name='recorder',
        env=ENV,
    )
    wait_for(
        lambda: 'analysis ready' in procs.output(rec) or rec.poll() is not None, 60, 'recorder'
    )
    pub = procs.start([sys.executable, str(PUBLISHER), str(rate), '30'], name='publisher')
    wait_for(lambda: 'READY' in procs.output(pub) or pub.poll() is not None, 60, 'publisher')

    def durable() -> int:
        found = DURABLE.findall(procs.output(rec))
        return int(found[-1][1]) if found else 0

    wait_for(lambda: durable() >= 4 * rate * interval, 60, 'a few flushes')
    time.sleep(0.1)  # mid-interval: messages in memory, maybe a chunk half written
    procs.stop(rec, signal.SIGKILL)
    assert rec.returncode == -signal.SIGKILL
    on_disk = durable()
    published = PUBLISHED.findall(procs.output(pub))
    published_at_kill = int(published[-1]) if published else 0
    procs.stop(pub)
    with pytest.raises(Exception, match='fsm-bag recover'):
        open_bag(bag)

    fix = subprocess.run(
        [str(BIN / 'fsm-bag'), 'recover', str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert fix.returncode == 0, fix.stderr
    by_rosbags, rosbags_counts = KIT.read_rosbags(bag)
    by_mcap, mcap_counts = KIT.read_mcap(bag)
    by_rclpy = KIT.read_rclpy(bag)
    assert rosbags_counts == mcap_counts
    assert {t: len(v) for t, v in by_rclpy.items()} == mcap_counts
    for topic in mcap_counts:
        want = _ordered(by_rclpy[topic])
        assert _ordered(by_mcap[topic]) == want, topic
        assert _ordered(by_rosbags[topic]) == want, topic
    total = sum(mcap_counts.values())
    assert total >= on_disk  # everything up to the last flush the recorder reported
    for topic in ('/fsm/measured', '/fsm/command'):
        xs = [m[1]['vector']['x'] for m in by_rclpy[topic]]
        assert xs == [float(i) for i in range(len(xs))], f'{topic}: not a gap-free prefix'
    # and what is missing is at most about one flush interval (plus delivery and log lag)
    lost = published_at_kill - len(by_rclpy['/fsm/measured'])
    assert lost <= rate * (interval + 0.1 + 0.5), (
        published_at_kill,
        len(by_rclpy['/fsm/measured']),
    )


# -- discovery, QoS, SIGTERM ----------------------------------------------------------------


def test_a_recorder_that_joins_late_gets_the_streams_history_a_loop_subscriber_does_not(
    procs, tmp_path
) -> None:
    """The contract's streams are transient-local (fsm_msgs_py.qos): a recorder that matches a
    writer after it published still records those samples, while an in-loop (volatile)
    subscriber that joins then sees none of them: no stale sample reaches a control law."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped

    from fsm_runtime import qos_profiles

    n = 1000  # < STREAM_DEPTH
    pub = procs.start(
        [sys.executable, str(PUBLISHER), '1000', '1', '--subscribers', '0', '--linger', '60'],
        name='publisher',
    )
    wait_for(lambda: 'DONE' in procs.output(pub) or pub.poll() is not None, 60, 'publisher end')
    assert f'DONE {n}' in procs.output(pub), procs.output(pub)
    # all published before anyone subscribed; now a loop subscriber and a recorder join
    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node(f'late_loop_{os.getpid()}')
    seen: list[int] = []
    node.create_subscription(
        Vector3Stamped,
        '/fsm/measured',
        lambda m: seen.append(int(m.vector.x)),
        qos_profiles.STREAM_SUB_LOSSLESS,
    )
    bag = tmp_path / 'bag'
    rec = procs.start(
        recorder_argv(bag, 'topics:=[measured, command]', 'analysis:=false'),
        name='recorder',
        env=ENV,
    )
    try:
        wait_for(
            lambda: 'subscribed /fsm/measured' in procs.output(rec) or rec.poll() is not None,
            60,
            'the recorder to subscribe measured',
        )
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert node.count_publishers('/fsm/measured') == 1
    finally:
        node.destroy_node()
    assert seen == []
    assert procs.stop(rec) == 0, procs.output(rec)
    with open_bag(bag) as b:
        for topic in ('/fsm/measured', '/fsm/command'):
            stamps = read_vector3(b, topic).stamp_ns
            assert sorted(stamps.tolist()) == [i * 1_000_000 for i in range(n)], topic
    assert procs.stop(pub) in (0, -signal.SIGINT)


def test_a_volatile_third_party_publisher_of_a_stream_is_recorded(procs, tmp_path) -> None:
    """A gimbal stack publishing `reference` with rclpy's default QoS (reliable, volatile)
    cannot match the recorder's transient-local request; the recorder re-subscribes to it."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped

    bag = tmp_path / 'bag'
    rec = procs.start(
        recorder_argv(bag, 'topics:=[reference]', 'analysis:=false', 'discovery_period_s:=0.1'),
        name='recorder',
        env=ENV,
    )
    wait_for(lambda: 'analysis ready' in procs.output(rec) or rec.poll() is not None, 60, 'rec')
    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node(f'gimbal_{os.getpid()}')
    pub = node.create_publisher(Vector3Stamped, '/fsm/reference', 10)
    sent = 0
    try:
        wait_for(
            lambda: 're-subscribing' in procs.output(rec) or rec.poll() is not None,
            30,
            'the recorder to re-subscribe',
        )
        wait_for(lambda: pub.get_subscription_count() > 0, 30, 'the recorder to match')
        msg = Vector3Stamped()
        msg.header.frame_id = 'fsm_mirror'
        for i in range(200):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, i * 1_000_000
            pub.publish(msg)
            sent += 1
            time.sleep(0.002)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    finally:
        node.destroy_node()
    assert procs.stop(rec) == 0, procs.output(rec)
    assert 'publishers offer reliable/volatile' in procs.output(rec), procs.output(rec)
    with open_bag(bag) as b:
        assert b.topics['/fsm/reference'].count == sent
        assert b.topics['/fsm/reference'].qos[0].durability == 'volatile'


def test_late_topic_is_discovered_with_its_offered_qos_and_sigterm_closes(procs, tmp_path) -> None:
    """A topic that appears later, QoS adaptation, splitting, lz4, and SIGTERM."""
    bag = tmp_path / 'late'
    rec = procs.start(
        recorder_argv(
            bag,
            'topics:=[measured, command, late/points]',
            'discovery_period_s:=0.1',
            'analysis:=false',
            'max_file_duration_s:=1.0',
            'compression:=lz4',
        ),
        name='recorder',
        env=ENV,
    )
    wait_for(
        lambda: 'analysis ready' in procs.output(rec) or rec.poll() is not None, 60, 'recorder'
    )
    pub = procs.start(
        [sys.executable, str(PUBLISHER), '500', '3', '--late', '/fsm/late/points', '1.0'],
        name='publisher',
    )
    wait_for(lambda: 'LATE' in procs.output(pub) or pub.poll() is not None, 90, 'publisher end')
    out = procs.output(pub)
    n = int(re.search(r'DONE (\d+)', out).group(1))
    late = int(re.search(r'LATE (\d+)', out).group(1))
    time.sleep(0.5)
    assert procs.stop(rec, signal.SIGTERM) == 0
    log = procs.output(rec)
    assert 'subscribed to /fsm/late/points (geometry_msgs/msg/PointStamped), which appeared' in log
    with open_bag(bag) as b:  # complete: no recovery needed
        assert b.topics['/fsm/measured'].count == n
        assert b.topics['/fsm/command'].count == n
        points = b.topics['/fsm/late/points']
        assert points.msgtype == 'geometry_msgs/msg/PointStamped'
        assert 0 < points.count <= late
        assert points.qos[0].reliability == Reliability.BEST_EFFORT
        meta = b.metadata
        assert meta is not None
        (record,) = [t for t in meta.topics if t.name == '/fsm/late/points']
        assert record.qos[0].reliability == Reliability.BEST_EFFORT
        assert record.message_count == points.count
        assert len(b.files) >= 2  # split every second of log time
        assert {c for f in b.files for c in f.compression} == {'lz4'}
    assert procs.stop(pub) in (0, -signal.SIGINT)
