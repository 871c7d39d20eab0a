"""The sensitivity study's rule chain reproduces the paper scenario at its own setting."""

from __future__ import annotations

import pytest

from fsm_analysis.prediction import predict
from fsm_analysis.scenario import load_scenario
from fsm_analysis.sensitivity import row


@pytest.mark.slow
def test_rules_at_the_paper_setting_give_the_paper_scenario() -> None:
    r = row(load_scenario('paper-vibration'), latency=2, addon_ms=2.0)
    sc = load_scenario('paper-vibration')
    assert r.q_cutoff_hz == pytest.approx(sc.controller.section('dob').q_cutoff_hz, rel=2e-3)
    assert r.arc_k == pytest.approx(sc.controller.section('arc').k, rel=2e-3)
    for mode in ('pid', 'dob', 'arc'):
        assert r.vibration[mode] == pytest.approx(predict(sc, mode).rms * 1e6, rel=5e-3)
    assert r.vibration['pid'] == pytest.approx(82.4228, rel=1e-6)  # calibrated
    assert r.static['pid'] == pytest.approx(1.6938, rel=1e-6)  # calibrated
