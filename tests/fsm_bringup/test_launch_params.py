"""fsm-launch's reading of a user parameter file: typos are named, bad YAML is one line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fsm_bringup import launch
from fsm_bringup.launch import lockstep_rate, main, params_warnings
from fsm_bringup.paramfile import read_ros_yaml


def test_a_misspelt_node_or_parameter_is_named(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/fsm/controllr:\n  ros__parameters:\n    mode: arc\n'
        '/fsm/controller:\n  ros__parameters:\n    arc:\n      kk: 1.0\n      k: 0.5\n'
        '    use_sim_time: true\n'
        '/**:\n  ros__parameters:\n    anything: 1\n'
    )
    warnings = params_warnings(read_ros_yaml(path))
    assert len(warnings) == 2
    assert "no node 'controllr' in the graph" in warnings[0]
    assert "controller has no parameter 'arc.kk' (did you mean 'arc.k'?)" in warnings[1]


def test_every_documented_parameter_is_known(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(
        '/fsm/plant_sim:\n  ros__parameters:\n    duration_s: 1.0\n    resonance_hz: [200.0]\n'
        '/fsm/vibration:\n  ros__parameters:\n    gain: 2.0\n'
        '/fsm/analysis:\n  ros__parameters:\n    output: x\n'
    )
    assert params_warnings(read_ros_yaml(path)) == []


def test_bad_yaml_is_one_line_with_the_place(tmp_path: Path) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_text('a: [1\n')
    with pytest.raises(ValueError, match=r'bad.yaml: not valid YAML \(line 2, column 1\)') as exc:
        read_ros_yaml(path)
    assert '\n' not in str(exc.value)


@pytest.mark.parametrize(
    ('argv', 'reason'),
    [
        (['fsm-launch', '--duration', '-1'], 'argument --duration: must be a finite number'),
        (['fsm-launch', '--foxglove', '0'], 'argument --foxglove: must be >= 1, got 0'),
        (['fsm-launch', '--stop-timeout', 'soon'], "--stop-timeout: expected a number, got 'soon'"),
        (
            ['fsm-ctl', '--timeout', 'x', 'mode', 'arc'],
            "argument --timeout: expected a number, got 'x'",
        ),
        (['fsm-ctl', 'lifecycle', 'controller', 'explode'], 'invalid choice'),
        (['fsm-demo', '--bogus'], 'unrecognized arguments: --bogus'),
        (['fsm-launch', '--nodes', 'plant,recorder'], "argument --nodes: unknown node 'plant'"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(argv: list[str], reason: str) -> None:
    proc = subprocess.run(
        [str(Path(sys.executable).parent / argv[0]), *argv[1:]],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.count('\n') == 1, proc.stderr
    assert reason in proc.stderr
    assert f'(see {argv[0]} --help)' in proc.stderr


def test_nodes_not_in_the_graph_are_refused_before_anything_starts(tmp_path: Path, capsys) -> None:
    # the recorder is in the graph only with --record
    code = main(['--nodes', 'analysis', '--log-dir', str(tmp_path), '--quiet'])
    assert code == 2
    err = capsys.readouterr().err
    assert 'analysis is not in this graph' in err
    assert err.count('\n') == 1


def test_the_lockstep_rate_comes_from_the_plants_own_log_times() -> None:
    from fsm_runtime import markers

    log = (
        '[INFO] [1766050000.000000000] [fsm.plant_sim]: waiting for readers\n'
        f'[INFO] [1766050001.250000000] [fsm.plant_sim]: {markers.RUN_STARTED} (3 readers)\n'
        '[INFO] [1766050005.250000000] [fsm.plant_sim]: simulated 10000 samples (2 s): done\n'
    )
    assert lockstep_rate(log) == (10000, 10000 / 4.0)
    later = '[INFO] [1766050009.250000000] [fsm.plant_sim]: plant stopped at sample 10000 (2 s)\n'
    assert lockstep_rate(log + later) == (10000, 10000 / 4.0)  # the duration's end counts
    stopped = log.replace('simulated 10000 samples (2 s): done', 'plant stopped at sample 5000')
    assert lockstep_rate(stopped) == (5000, 5000 / 4.0)
    assert lockstep_rate(log.splitlines()[0]) is None  # a run that never started


def _prepared(tmp_path: Path, *argv: str) -> dict:
    from fsm_bringup.launch import build_parser, prepare

    per_node, _ = prepare(build_parser().parse_args([*argv, '--log-dir', str(tmp_path)]))
    return per_node


def test_a_real_time_controller_takes_the_newest_sample_unless_told_otherwise(
    tmp_path: Path,
) -> None:
    """Free-running without a recording, the controller is not lossless (as the plant's
    subscriptions are not): lossless, it builds every state whoever listens, which nearly
    doubled a 5-kHz loop's measurement-to-command latency (docs/benchmarks.md)."""
    assert 'lossless' not in _prepared(tmp_path)['controller']  # lock-step: the default, True
    assert _prepared(tmp_path, '--time-mode', 'realtime')['controller']['lossless'] is False
    own = tmp_path / 'own.yaml'
    own.write_text('/fsm/controller:\n  ros__parameters:\n    lossless: true\n')
    args = ('--time-mode', 'realtime', '--params', str(own))
    assert _prepared(tmp_path, *args)['controller']['lossless'] is True
    by_file = tmp_path / 'rt.yaml'
    by_file.write_text('/fsm/plant_sim:\n  ros__parameters:\n    time_mode: realtime\n')
    assert _prepared(tmp_path, '--params', str(by_file))['controller']['lossless'] is False
    # a recording wants every state and sample: lossless, whatever the latency costs
    recorded = _prepared(tmp_path, '--time-mode', 'realtime', '--record', str(tmp_path / 'b'))
    assert 'lossless' not in recorded['controller']


def _realtime_bag(path: Path, stamps: np.ndarray, *, lose: int | None, recorder_says: int) -> None:
    """A recorded real-time run's plant-stamped streams: `stamps` are the samples the plant
    made (gaps: cycles it missed), the last unanswered; `lose` drops one measurement."""
    from fsm_bag import BagWriter, BagWriterOptions
    from fsm_bag.metadata import MISSING_PREFIX
    from fsm_msgs_py import cdr, topics

    names = [f'/fsm/{s.name}' for s in launch.PLANT_STAMPED]
    custom = {f'{MISSING_PREFIX}{n}': str(recorder_says) for n in names}
    n = stamps.size
    data = {
        topics.MEASURED: cdr.encode_vector3_stamped(stamps, np.zeros((n, 2))),
        topics.ACCELEROMETER: cdr.encode_accel_stamped(stamps, np.zeros((n, 2))),
        topics.COMMAND: cdr.encode_vector3_stamped(stamps[:-1], np.zeros((n - 1, 2))),
        topics.CONTROLLER_STATE: cdr.encode_controller_state(
            stamps[:-1], 'pid', 0, np.zeros((n - 1, 2))
        ),
    }
    with BagWriter(path, options=BagWriterOptions(custom_data=custom)) as writer:
        for spec in launch.PLANT_STAMPED:
            name = f'/fsm/{spec.name}'
            writer.add_topic(name, spec.type)
            for i, (stamp, raw) in enumerate(zip(stamps, data[spec], strict=False)):
                if not (spec is topics.MEASURED and i == lose):
                    writer.write(name, int(stamp), raw)


@pytest.mark.parametrize(('lose', 'complete'), [(None, True), (40, False)])
def test_a_real_time_bag_is_checked_against_the_samples_the_plant_made(
    tmp_path: Path, lose: int | None, complete: bool
) -> None:
    # 200 ticks on a 1-ms grid of 212 periods: 12 cycles missed, which the recorder's gap
    # count (told 15 here: it rounds jitter) takes for samples lost
    grid = np.arange(212) * 1_000_000 + 10**15
    stamps = np.delete(grid, [*range(20, 27), 90, 91, 150, 151, 152])
    _realtime_bag(tmp_path / 'bag', stamps, lose=lose, recorder_says=15)
    check = launch.check_bag(
        tmp_path / 'bag',
        recorder=None,
        namespace='/fsm',
        lockstep=False,
        missed_cycles=12,
        made=stamps.size,
    )
    text = '\n'.join(check.lines)
    assert check.complete is complete, text
    if complete:
        assert '/fsm/measured: 200 messages, none missing' in text
        assert '/fsm/command: 199 messages, none missing' in text  # the last one unanswered
    else:
        assert '/fsm/measured: 199 messages, 1 missing' in text
        assert '1 samples missing' in text
    # without the plant's count (no stop line) the gap count is used, up to 12 gaps excused
    fallback = launch.check_bag(
        tmp_path / 'bag', recorder=None, namespace='/fsm', lockstep=False, missed_cycles=12
    )
    assert not fallback.complete  # 15 inferred, 12 excused
