"""Scenario files: loading, inheritance, validation, calibration and design-rule provenance."""

from __future__ import annotations

from pathlib import Path

import pytest

from fsm_analysis import paper
from fsm_analysis.errors import ScenarioError
from fsm_analysis.prediction import calibrate, predict
from fsm_analysis.scenario import list_scenarios, load_scenario
from fsm_control import ControllerConfig


def test_bundled_scenarios_load() -> None:
    names = list_scenarios()
    assert {'paper-static', 'paper-vibration', 'model-error', 'airborne'} <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.n_steps == round(sc.duration_s * 5000)


def test_static_inherits_everything_but_the_vibration() -> None:
    vib, sta = load_scenario('paper-vibration'), load_scenario('paper-static')
    assert sta.vibration is None
    assert sta.condition == 'static'
    assert sta.plant == vib.plant
    assert sta.controller == vib.controller


def test_scenario_gains_are_the_design_rule_defaults() -> None:
    """The paper scenario's gains are the fsm_control defaults, which the rules produce."""
    sc = load_scenario('paper-vibration').controller
    default = ControllerConfig()
    assert sc.loop == default.loop
    assert dict(sc.sections) == dict(default.sections)


@pytest.mark.slow
def test_calibrated_knobs_reproduce() -> None:
    sc = load_scenario('paper-vibration')
    cal = calibrate(
        sc,
        static_rms=paper.TABLES['static']['pid']['rms'] * 1e-6,
        vibration_rms=paper.TABLES['vibration']['pid']['rms'] * 1e-6,
    )
    assert sc.plant.sensor.noise_rms == pytest.approx(cal.noise_rms, rel=1e-3)
    assert sc.plant.coupling[0] == pytest.approx(cal.coupling, rel=1e-3)
    # and with the stored values the PID predictions hit the two paper figures
    assert predict(sc, 'pid').rms * 1e6 == pytest.approx(82.4228, rel=1e-3)
    assert predict(load_scenario('paper-static'), 'pid').rms * 1e6 == pytest.approx(
        1.6938, rel=1e-3
    )


def test_bad_scenarios(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match='no scenario'):
        load_scenario('does-not-exist')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\nfoo: 1\n')
    with pytest.raises(ScenarioError, match='unknown key'):
        load_scenario(bad)
    bad.write_text('base: paper-vibration\ncontroller:\n  dob.q_order: 1\n')
    with pytest.raises(ScenarioError, match=r'dob.q_order must be >= 2'):
        load_scenario(bad)
    bad.write_text('base: paper-vibration\nplant:\n  sensor.noise_rms: -1\n')
    with pytest.raises(ScenarioError, match='noise_rms'):
        load_scenario(bad)
    bad.write_text(': : :\n')
    with pytest.raises(ScenarioError, match='YAML'):
        load_scenario(bad)
    bad.write_text('base: paper-vibration\ncondition: vibration\nvibration: null\n')
    with pytest.raises(ScenarioError, match='needs a vibration'):
        load_scenario(bad)
    loop = tmp_path / 'loop.yaml'
    loop.write_text(f'base: {loop}\n')
    with pytest.raises(ScenarioError, match='circular'):
        load_scenario(loop)
