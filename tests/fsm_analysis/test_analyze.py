"""fsm-analyze on synthetic recordings of offline-engine runs: segments, tables, pooling, CLI.

The bags are what a lock-step recording of the same run would hold (`write_trace_bag`), so
every number can be checked against the engine's own arrays.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsm_analysis.bag_analysis import AnalysisOptions, analyze_bag, result_document
from fsm_analysis.cli.analyze import main
from fsm_analysis.engine import Trace, simulate
from fsm_analysis.metrics import mean_metrics
from fsm_analysis.scenario import load_scenario
from fsm_analysis.synthetic import encode_parameter_event, write_trace_bag
from fsm_bag import BagWriter, BagWriterOptions, open_bag
from fsm_msgs_py.cdr import encode_controller_state, encode_vector3_stamped
from fsm_vibration import Coupling, VibrationSource

N = 8000  # 1.6 s at 5 kHz
SWITCHES = [(2000, 'arc'), (4000, 'pid'), (6000, 'dob')]
QUIET = 4000  # base_accel is 0 before this sample (static), vibration after
SETTLE_S = 0.1


@pytest.fixture(scope='module')
def run() -> tuple[Trace, np.ndarray]:
    sc = load_scenario('paper-vibration')
    accel = VibrationSource(config=sc.vibration, dt=sc.dt, n_axes=2).generate(N).mirror
    accel[:QUIET] = 0.0
    dist = Coupling(gain=sc.plant.coupling).disturbance(accel)[:, None, :]
    trace = simulate(
        controller=sc.controller,
        plant=sc.plant,
        n_steps=N,
        seeds=[0],
        disturbance=dist,
        schedule=SWITCHES,
    )
    return trace, accel


@pytest.fixture(scope='module')
def bag(run, tmp_path_factory) -> Path:
    trace, accel = run
    return write_trace_bag(tmp_path_factory.mktemp('an') / 'run', trace, accel=accel)


def _expected(trace: Trace, pieces: list[tuple[int, int]]) -> dict[str, float]:
    """Metrics of the pieces [start, stop) after settling, concatenated per axis."""
    settle = round(SETTLE_S / trace.dt)
    err = trace.error[:, 0, :]
    records = [np.concatenate([err[a + settle : b, axis] for a, b in pieces]) for axis in (0, 1)]
    return mean_metrics(records).scaled(1e6).as_dict()


def test_segments_tables_and_pooling_match_the_engine(run, bag) -> None:
    trace, _ = run
    result = analyze_bag(bag, settle_s=SETTLE_S)
    assert result.mode_source == 'controller/state'
    assert result.condition_source == 'base_accel'
    got = [(s.condition, s.mode, s.start, s.stop) for s in result.segments]
    assert got == [
        ('static', 'pid', 0, 2000),
        ('static', 'arc', 2000, 4000),
        ('vibration', 'pid', 4000, 6000),
        ('vibration', 'dob', 6000, 8000),
    ]
    tables = result.tables()
    assert set(tables) == {'static', 'vibration'}
    assert list(tables['static']) == ['pid', 'arc']
    cases = {
        ('static', 'pid'): [(0, 2000)],
        ('static', 'arc'): [(2000, 4000)],
        ('vibration', 'pid'): [(4000, 6000)],
        ('vibration', 'dob'): [(6000, 8000)],
    }
    for (cond, mode), pieces in cases.items():
        want = _expected(trace, pieces)
        for metric in ('max', 'mean', 'rms'):
            assert tables[cond][mode][metric] == pytest.approx(want[metric], rel=1e-12)
    assert result.case('vibration', 'pid').peaks(1)[0] < 100.0  # the vibration, not noise


def test_a_mode_in_several_segments_is_pooled(run, tmp_path) -> None:
    trace, _ = run
    modes = ['pid'] * 2000 + ['arc'] * 2000 + ['pid'] * 4000
    path = write_trace_bag(tmp_path / 'pooled', trace, mode_names=modes, accel=None)
    result = analyze_bag(path, settle_s=SETTLE_S)
    assert result.condition_source.startswith('assumed')  # no base_accel: taken as static
    case = result.case('static', 'pid')
    assert case.pooled
    assert case.segments == (0, 2)
    want = _expected(trace, [(0, 2000), (4000, 8000)])
    assert case.metrics.rms == pytest.approx(want['rms'], rel=1e-12)
    assert case.n_samples == (2000 - 500) + (4000 - 500)
    assert any('pools segments 0, 2' in n for n in result.pooled_notes())
    doc = result_document(result)
    assert doc['pooled']['static']['pid'] == [0, 2]


def test_parseval_on_each_analyzed_cell(bag) -> None:
    result = analyze_bag(bag, settle_s=SETTLE_S)
    for case in result.cases:
        x = np.concatenate([r * r for r in case.records])
        time_rms = math.sqrt(float(np.mean(x))) * 1e6
        assert case.cumulative_rms_top == pytest.approx(time_rms, rel=1e-9)
        assert case.time_rms == pytest.approx(time_rms, rel=1e-12)


def test_mode_falls_back_to_controller_mode_then_parameter_events(run, tmp_path) -> None:
    trace, accel = run
    direct = analyze_bag(write_trace_bag(tmp_path / 'a', trace, accel=accel), settle_s=SETTLE_S)
    via_topic = analyze_bag(
        write_trace_bag(tmp_path / 'b', trace, accel=accel, state=False), settle_s=SETTLE_S
    )
    assert via_topic.mode_source == 'controller/mode'
    assert via_topic.tables() == direct.tables()

    # no mode topics at all, only /parameter_events of the controller (and of another node)
    path = write_trace_bag(
        tmp_path / 'c', trace, accel=None, state=False, mode_topic=False, clock_every=0
    )
    events = tmp_path / 'd'
    with BagWriter(events, options=BagWriterOptions(fsync=False)) as w, open_bag(path) as b:
        for name, info in b.topics.items():
            w.add_topic(name, info.msgtype, qos=info.qos)
        w.add_topic('/parameter_events', 'rcl_interfaces/msg/ParameterEvent')
        extra = [
            (0, encode_parameter_event('/fsm/controller', 'mode', 'pid', new=True)),
            (1, encode_parameter_event('/fsm/plant_sim', 'mode', 'arc')),
            (2000 * 200_000, encode_parameter_event('/fsm/controller', 'mode', 'arc')),
            (4000 * 200_000, encode_parameter_event('/fsm/controller', 'mode', 'pid')),
            (6000 * 200_000, encode_parameter_event('/fsm/controller', 'mode', 'dob')),
            (6000 * 200_000, encode_parameter_event('/fsm/vibration', 'enabled', False)),
        ]
        msgs = [(m.log_time_ns, m.topic, m.data) for m in b.messages()]
        msgs += [(t, '/parameter_events', d) for t, d in extra]
        for t, topic, d in sorted(msgs, key=lambda m: m[0]):
            w.write(topic, t, d)
    result = analyze_bag(events, settle_s=SETTLE_S)
    assert result.mode_source.startswith('/parameter_events')
    assert result.condition_source.startswith('/parameter_events')
    assert [(s.condition, s.mode) for s in result.segments] == [
        ('vibration', 'pid'),
        ('vibration', 'arc'),
        ('vibration', 'pid'),
        ('static', 'dob'),
    ]


def test_a_state_topic_in_another_layout_falls_back_to_controller_mode(run, tmp_path) -> None:
    trace, accel = run
    src = write_trace_bag(tmp_path / 'src', trace, accel=accel, clock_every=0)
    bad = tmp_path / 'bad'
    foreign = encode_controller_state([0], ['pid'], [0], [[0.0, 0.0]])[0]
    foreign = foreign.replace(b'tilt', b'tilX')
    with open_bag(src) as b, BagWriter(bad, options=BagWriterOptions(fsync=False)) as w:
        for name, info in b.topics.items():
            w.add_topic(name, info.msgtype, qos=info.qos)
        for m in b.messages():
            w.write(m.topic, m.log_time_ns, foreign if m.topic.endswith('/state') else m.data)
    result = analyze_bag(bad, settle_s=SETTLE_S)
    assert result.mode_source == 'controller/mode'
    assert any('not usable for the mode' in n for n in result.notes)
    assert result.tables() == analyze_bag(src, settle_s=SETTLE_S).tables()


def test_repeated_samples_count_once(run, tmp_path) -> None:
    """A lock-step plant re-sends an unanswered sample: same stamp, counted once."""
    trace, _ = run
    src = write_trace_bag(tmp_path / 'src', trace, accel=None, state=False, clock_every=0)
    dup = tmp_path / 'dup'
    with open_bag(src) as b, BagWriter(dup, options=BagWriterOptions(fsync=False)) as w:
        for name, info in b.topics.items():
            w.add_topic(name, info.msgtype, qos=info.qos)
        for m in b.messages():
            w.write(m.topic, m.log_time_ns, m.data)
            if m.topic == '/fsm/measured' and m.log_time_ns % (1000 * 200_000) == 0:
                w.write(m.topic, m.log_time_ns, m.data)
    a = analyze_bag(src, settle_s=SETTLE_S, mode='pid')
    b = analyze_bag(dup, settle_s=SETTLE_S, mode='pid')
    assert b.tables() == a.tables()
    assert any('repeated measured stamps' in n for n in b.notes)


# -- command line ------------------------------------------------------------------------------


def test_cli_prints_tables_and_writes_json_report_and_figures(bag, tmp_path, capsys) -> None:
    out = tmp_path / 'report'
    js = tmp_path / 'r.json'
    code = main([str(bag), '--settle', str(SETTLE_S), '--out', str(out), '--json', str(js)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert 'Table 2: static conditions' in captured.out
    assert 'Table 3: vibration conditions' in captured.out
    assert 'PID+DOB' in captured.out
    doc = json.loads(js.read_text())
    # the keys of fsm-experiment's JSON
    assert {'units', 'tables', 'paper', 'ratios', 'paper_ratios', 'findings'} <= set(doc)
    assert set(doc['tables']['vibration']['pid']) == {'max', 'mean', 'rms'}
    assert doc['units'] == 'urad'
    assert len(doc['segments']) == 4
    for name in (
        'report.md',
        'overview.png',
        'static_asd.png',
        'vibration_time.png',
        'cumulative_rms.png',
    ):
        assert (out / name).stat().st_size > 0, name
    report = (out / 'report.md').read_text()
    assert '## Segments' in report
    assert 'Table 3' in report


def _bad(args: list[str], capsys) -> tuple[int, str]:
    code = main(args)
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, captured.err
    assert 'Traceback' not in captured.err
    assert lines[0].startswith('fsm-analyze: error: ')
    return code, lines[0]


def test_cli_bad_input_is_one_line_and_nonzero(bag, tmp_path, capsys) -> None:
    code, line = _bad([str(tmp_path / 'missing')], capsys)
    assert code == 1
    assert 'no such bag' in line

    empty_dir = tmp_path / 'empty'
    empty_dir.mkdir()
    code, line = _bad([str(empty_dir)], capsys)
    assert code == 1
    assert 'not a rosbag2 MCAP bag' in line

    foreign = tmp_path / 'notes.mcap'
    foreign.write_text('this is not an MCAP file\n' * 10)
    code, _ = _bad([str(foreign)], capsys)
    assert code == 1

    truncated = tmp_path / 'truncated'
    shutil.copytree(bag, truncated)
    (file,) = truncated.glob('*.mcap')
    with open(file, 'r+b') as handle:
        handle.truncate(file.stat().st_size // 2)
    code, line = _bad([str(truncated)], capsys)
    assert code == 1
    assert 'fsm-bag recover' in line

    zero = tmp_path / 'zero.mcap'
    zero.write_bytes(b'')
    assert _bad([str(zero)], capsys)[0] == 1

    nothing = tmp_path / 'nothing_recorded'
    with BagWriter(nothing, options=BagWriterOptions(fsync=False)):
        pass
    code, line = _bad([str(nothing)], capsys)
    assert code == 1
    assert 'no /fsm/measured topic' in line

    no_measured = tmp_path / 'no_measured'
    with BagWriter(no_measured, options=BagWriterOptions(fsync=False)) as w:
        w.add_topic('/fsm/command', 'geometry_msgs/msg/Vector3Stamped')
        w.write('/fsm/command', 1, encode_vector3_stamped([0], [[0.0, 0.0]])[0])
    code, line = _bad([str(no_measured)], capsys)
    assert code == 1
    assert 'no /fsm/measured topic' in line

    code, line = _bad([str(bag), '--namespace', '/other'], capsys)
    assert code == 1
    assert '/other/measured' in line

    code, line = _bad([str(bag), '--settle', '5'], capsys)
    assert code == 1
    assert 'settling time' in line

    code, line = _bad([str(bag), '--settle', '-1'], capsys)
    assert code == 1

    code, line = _bad([str(bag), '--bogus'], capsys)
    assert code == 2
    assert 'unrecognized arguments' in line


def test_console_script_reports_without_traceback(tmp_path) -> None:
    exe = Path(sys.executable).parent / 'fsm-analyze'
    proc = subprocess.run(
        [str(exe), str(tmp_path / 'nothing')],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith('fsm-analyze: error: no such bag')
    assert 'Traceback' not in proc.stderr


def test_options_validate() -> None:
    with pytest.raises(Exception, match='condition'):
        AnalysisOptions(condition='windy')
