"""Mode excite through the real node graph (fsm-launch --mode excite --record), then fsm-sysid.

No new plumbing: the controller node declares `excite.*` from the law's section like any other
law, the launcher selects the mode, the recorder records, `fsm-sysid` identifies the bag.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import yaml

from fsm_analysis.sysid import identify
from fsm_analysis.sysid.bag import read_sweep_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
SIM_SECONDS = 3.0  # 15000 samples at 5 kHz; the lock-step graph runs ~1-2 ms per sample


def _recorder_available() -> bool:
    try:
        return importlib.util.find_spec('fsm_analysis.node') is not None
    except (ImportError, ValueError):
        return False


@pytest.mark.skipif(
    not _recorder_available(),
    reason='the recorder node fsm_analysis/node.py (fsm-launch --record) is not there yet',
)
def test_excitation_through_the_node_graph_identifies_equation_1(tmp_path: Path, procs) -> None:
    extra = tmp_path / 'extra.yaml'
    extra.write_text(
        yaml.safe_dump(
            {'/fsm/plant_sim': {'ros__parameters': {'duration_s': SIM_SECONDS}}},
            default_flow_style=False,
        )
    )
    bag = tmp_path / 'sweep'
    launch = procs.start(
        [
            str(BIN / 'fsm-launch'),
            '--scenario',
            'paper-static',
            '--mode',
            'excite',
            '--params',
            str(extra),
            '--record',
            str(bag),
            '--duration',
            '90',
            '--log-dir',
            str(tmp_path / 'logs'),
        ],
        name='fsm-launch',
    )
    launch.wait(timeout=150)
    logs = '\n'.join(
        f'--- {p.name}\n{p.read_text(errors="replace")[-2000:]}'
        for p in sorted((tmp_path / 'logs').glob('*.log'))
    )
    assert bag.exists(), f'no bag recorded\n{procs.output(launch)}\n{logs}'
    record = read_sweep_bag(bag)
    res = identify(record)
    m = res.model
    print(f'graph sweep: {record.n_samples} samples, num {m.num}, den {m.den}, notes {res.notes}')
    assert m.num[0] == pytest.approx(455000.0, rel=0.02)
    assert m.den[1] == pytest.approx(32.5, rel=0.02)
    assert m.den[2] == pytest.approx(77000.0, rel=0.02)
    assert res.fit.time_error_after <= res.fit.time_error_before
