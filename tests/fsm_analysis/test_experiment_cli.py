"""`fsm-experiment` from the installed entry point: tables, JSON layout, figures, report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


@pytest.mark.slow
def test_paper_run_writes_json_figures_and_report(tmp_path: Path) -> None:
    out = tmp_path / 'run'
    js = tmp_path / 'r.json'
    proc = subprocess.run(
        [
            str(BIN / 'fsm-experiment'),
            'paper',
            '--seeds',
            '1',
            '--duration',
            '2',
            '--out',
            str(out),
            '--json',
            str(js),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert 'Table 3: vibration conditions' in proc.stdout
    doc = json.loads(js.read_text())
    for cond in ('static', 'vibration'):
        for mode in ('pid', 'dob', 'arc'):
            row = doc['tables'][cond][mode]
            assert set(row) == {'max', 'mean', 'rms'}
            assert 0 < row['mean'] < row['rms'] < row['max']
            assert doc['paper'][cond][mode]['rms'] > 0
    assert doc['paper']['vibration']['arc']['rms'] == 17.0788
    assert doc['ratios']['vibration']['pid_over_arc'] == pytest.approx(
        doc['tables']['vibration']['pid']['rms'] / doc['tables']['vibration']['arc']['rms']
    )
    assert any(f['claim'].startswith('PID/ARC') for f in doc['findings'])
    for name in (
        'fig09_static_time.png',
        'fig10_vibration_time.png',
        'fig11_vibration_asd.png',
        'cumulative_rms.png',
        'report.md',
    ):
        assert (out / name).stat().st_size > 1000
    assert 'Table 2' in (out / 'report.md').read_text()


def test_bad_arguments() -> None:
    proc = subprocess.run(
        [str(BIN / 'fsm-experiment'), 'run', 'no-such-scenario', '--no-plots'],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert 'no scenario' in proc.stderr
    assert 'Traceback' not in proc.stderr


@pytest.mark.parametrize(
    ('args', 'reason'),
    [
        (['paper', '--seeds', '-1'], 'argument --seeds: must be >= 0, got -1'),
        (['paper', '--duration', '0'], 'argument --duration: must be a finite number > 0'),
        (['paper', '--duration', 'nan'], 'argument --duration: must be a finite number > 0'),
        (['paper', '--jobs', 'two'], "argument --jobs: expected an integer, got 'two'"),
        (['run', 'paper-static', '--seeds', '1.5'], "expected an integer, got '1.5'"),
    ],
)
def test_bad_numbers_are_one_line_not_a_traceback(args: list[str], reason: str) -> None:
    # `paper --seeds -1` used to end in a 52-line PlantError traceback from a worker
    proc = subprocess.run(
        [str(BIN / 'fsm-experiment'), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.count('\n') == 1, proc.stderr
    assert reason in proc.stderr
