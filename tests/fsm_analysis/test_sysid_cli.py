"""`fsm-sysid`: the --simulate demonstration, bags, and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fsm_analysis.cli.sysid import main
from fsm_analysis.engine import simulate
from fsm_analysis.errors import SysIdError
from fsm_analysis.scenario import load_scenario
from fsm_analysis.sysid import SweepRecord, identify
from fsm_analysis.sysid.bag import write_sweep_bag
from fsm_bag import BagWriter, contract_qos
from fsm_msgs_py.cdr import encode_vector3_stamped

BIN = Path(sys.executable).parent


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line_error(rc: int, err: str, expected: str) -> None:
    assert rc == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith('fsm-sysid: sim')]
    assert len(lines) == 1, err
    assert lines[0].startswith('fsm-sysid: error: ')
    assert expected in lines[0], lines[0]
    assert 'Traceback' not in err


def test_simulate_then_identify_the_recorded_bag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'sim'
    bag = tmp_path / 'sweep'
    summary = tmp_path / 'summary.json'
    rc, text, err = _run(
        [
            '--simulate',
            '--duration',
            '4',
            '--out',
            str(out),
            '--json',
            str(summary),
            '--record',
            str(bag),
        ],
        capsys,
    )
    assert rc == 0, err
    print(text)
    data = json.loads(summary.read_text())
    num, den = data['model']['num'], data['model']['den']
    assert num[0] == pytest.approx(455000.0, rel=0.02)
    assert den == pytest.approx([1.0, 32.5, 77000.0], rel=0.02)
    assert data['fit']['time_error_percent']['after'] <= data['fit']['time_error_percent']['before']
    mg = data['truth']['margins']
    assert mg['fitted']['gain_margin_db'] == pytest.approx(mg['true']['gain_margin_db'], abs=1.0)
    assert mg['fitted']['phase_margin_deg'] == pytest.approx(
        mg['true']['phase_margin_deg'], abs=3.0
    )
    for name in (
        'model.yaml',
        'sysid.json',
        'fig02_sweep_fit.png',
        'fig04_differential_feedback.png',
        'time_step_fit.png',
    ):
        assert (out / name).is_file(), name
    params = yaml.safe_load((out / 'model.yaml').read_text())
    assert set(params) == {'/fsm/plant_sim', '/fsm/controller'}
    assert 'fit error' in text
    # The recorded bag gives the same model.
    rc, text, err = _run([str(bag), '--out', str(tmp_path / 'bag'), '--no-plots'], capsys)
    assert rc == 0, err
    again = json.loads((tmp_path / 'bag' / 'sysid.json').read_text())
    assert again['model']['num'][0] == pytest.approx(num[0], rel=1e-3)
    assert again['model']['den'] == pytest.approx(den, rel=1e-3)


def _pid_bag(path: Path) -> Path:
    sc = load_scenario('paper-static')
    trace = simulate(controller=sc.controller, plant=sc.plant, n_steps=6000, seeds=(0,))
    return write_sweep_bag(trace, path)


def _measured_only_bag(path: Path) -> Path:
    stamps = np.arange(100, dtype=np.int64) * 200_000
    msgs = encode_vector3_stamped(stamps, np.zeros((100, 3)), 'fsm_mirror')
    with BagWriter(path) as bag:
        bag.add_topic(
            '/fsm/measured', 'geometry_msgs/msg/Vector3Stamped', qos=contract_qos('stream')
        )
        for t, m in zip(stamps.tolist(), msgs, strict=True):
            bag.write('/fsm/measured', t, m)
    return path


@pytest.mark.parametrize(
    ('case', 'expected'),
    [
        ('too short', 'record too short'),
        ('no excitation', 'no excitation'),
        ('coherence too low', 'coherence too low'),
        ('missing topic', 'has no topic /fsm/command'),
        ('no such bag', 'does-not-exist'),
        ('bad excitation', 'f_hi must be above'),
    ],
)
def test_bad_input_is_one_line_on_stderr(
    case: str, expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = ['--out', str(tmp_path / 'out'), '--no-plots']
    argv = {
        'too short': ['--simulate', '--duration', '0.5'],
        'coherence too low': ['--simulate', '--duration', '1.5', '--amplitude', '1e-6'],
        'bad excitation': ['--simulate', '--excite-band', '100', '10'],
        'no such bag': [str(tmp_path / 'does-not-exist')],
    }.get(case)
    if case == 'no excitation':
        argv = [str(_pid_bag(tmp_path / 'pid'))]
    elif case == 'missing topic':
        argv = [str(_measured_only_bag(tmp_path / 'measured'))]
    assert argv is not None
    rc, _, err = _run([*argv, *out], capsys)
    _one_line_error(rc, err, expected)


def test_usage_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _run([], capsys)
    assert rc == 2
    assert err.startswith('fsm-sysid: error: a BAG is required')
    rc, _, err = _run([str(tmp_path), '--simulate'], capsys)
    assert rc == 2


def test_record_level_checks() -> None:
    t = np.arange(20000) * 2e-4
    quiet = SweepRecord(dt=2e-4, command=np.zeros((20000, 2)), measured=np.zeros((20000, 2)))
    with pytest.raises(SysIdError, match='no excitation'):
        identify(quiet)
    rng = np.random.default_rng(0)
    unrelated = SweepRecord(
        dt=2e-4, command=rng.normal(size=(20000, 2)), measured=rng.normal(size=(20000, 2))
    )
    with pytest.raises(SysIdError, match='coherence too low'):
        identify(unrelated)
    blind = SweepRecord(
        dt=2e-4,
        command=np.sin(t)[:, None] * np.ones((1, 2)),
        measured=np.zeros((20000, 2)),
        closed_loop=True,
    )
    with pytest.raises(SysIdError, match='without the excitation'):
        identify(blind)


def test_console_script_exit_status(tmp_path: Path) -> None:
    proc = subprocess.run(
        [str(BIN / 'fsm-sysid'), str(tmp_path / 'missing-bag')],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('fsm-sysid: error:')
