"""Robust auto-tuning (`fsm_analysis.autotune`, `fsm-experiment tune`)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from fsm_analysis import autotune as at
from fsm_analysis.cli.experiment import main
from fsm_analysis.engine import simulate, vibration_disturbance
from fsm_analysis.errors import ScenarioError
from fsm_analysis.montecarlo import bounded_lanes, load_uncertainty
from fsm_analysis.prediction import loop_analysis, mirror_accel_psd, plant_ss, predict
from fsm_analysis.scenario import load_scenario
from fsm_control import tuning
from fsm_control.parameters import config_from_params
from fsm_vibration import Coupling


@pytest.fixture(scope='module')
def scenario():  # type: ignore[no-untyped-def]
    return load_scenario('paper-vibration')


@pytest.fixture(scope='module')
def nominal(scenario):  # type: ignore[no-untyped-def]
    return at.plant_set(scenario, None)


@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
def test_the_fast_objective_is_the_predictor(scenario, nominal, mode: str) -> None:
    # Same loop, transfers rebuilt from the open-loop responses, noise by trapezoid instead
    # of the Lyapunov H2 norm: equal to `predict` and `margins` far below any tuning step.
    law = at.law_of(scenario.controller.with_updates({'mode': mode}), mode)
    ev = at.evaluate(
        law, nominal, at.scenario_spectrum(scenario), scenario.plant.sensor.noise_rms, margins=True
    )
    m = loop_analysis(scenario, mode).margins()
    assert ev.rms == pytest.approx(predict(scenario, mode).rms, rel=1e-6)
    assert ev.ms[0] == pytest.approx(m.ms, rel=1e-4)
    assert ev.gm_db[0] == pytest.approx(abs(20 * math.log10(m.gain_margin)), abs=1e-3)
    assert ev.pm_deg[0] == pytest.approx(abs(m.phase_margin_deg), abs=1e-3)


def test_tuner_finds_the_optimum_on_the_ms_bound(scenario, nominal) -> None:
    # The DOB's predicted RMS falls monotonically with its Q cutoff while Ms rises, so the
    # optimum is the first crossing of Ms = 2: located independently by the design rule's
    # bisection on `tuning.peak_sensitivity` (its own frequency grid and loop assembly).
    ctl = scenario.controller
    want = tuning.design_dob(ctl.loop, plant_ss(scenario.plant, scenario.dt), ms=2.0).value
    cutoffs = np.linspace(0.3, 1.0, 6) * want
    rms = [
        at.evaluate(
            at.law_of(ctl.with_updates({'mode': 'dob', 'dob.q_cutoff_hz': f}), 'dob'),
            nominal,
            at.scenario_spectrum(scenario),
            scenario.plant.sensor.noise_rms,
        ).rms
        for f in cutoffs
    ]
    assert all(np.diff(rms) < 0)  # the premise: monotone
    # start well below the optimum (inside the monotone stretch; below ~25 Hz the RMS falls
    # again towards plain PID's, a local optimum at the box edge): it must climb to the bound
    start = scenario.with_(controller=ctl.with_updates({'dob.q_cutoff_hz': want / 2}))
    problem = at.Problem(
        scenario=start,
        mode='dob',
        bounds=at.Bounds(ms=2.0),
        spectrum=at.scenario_spectrum(scenario),
        plants=nominal,
        q_orders=(2,),
        screen=4,
        starts=1,
    )
    result = at.tune(problem)
    assert result.values['dob.q_cutoff_hz'] == pytest.approx(want, rel=2e-3)
    assert result.tuned.worst_ms == pytest.approx(2.0, abs=2e-3)
    assert result.tuned.worst_ms <= 2.0 * (1 + 1e-6)


def test_with_pid_an_addon_searches_its_pid_part_too_and_ends_no_worse(scenario, nominal) -> None:
    """The larger search starts from the add-on's own optimum as well, so it can only gain
    (the gain itself, 53.9 -> 19.1 urad for the DOB on the model-error-no-mode set, is the
    worked example of docs/design.md); the bound still holds."""
    assert at.knobs_of('pid', with_pid=True) == at.KNOBS['pid']
    assert at.knobs_of('dob') == at.KNOBS['dob']
    knobs = at.knobs_of('dob', with_pid=True)
    assert knobs == ('dob.q_cutoff_hz', 'pid.p', 'pid.i', 'pid.d', 'pid.d_cutoff_hz')
    with pytest.raises(ScenarioError, match='unknown mode'):
        at.knobs_of('lqr')
    common = {
        'scenario': scenario,
        'mode': 'dob',
        'bounds': at.Bounds(ms=2.0),
        'spectrum': at.scenario_spectrum(scenario),
        'plants': nominal,
        'q_orders': (2,),
        'screen': 8,
        'starts': 1,
    }
    alone = at.tune(at.Problem(**common))
    both = at.tune(at.Problem(**common, knobs=knobs))
    assert set(both.values) >= set(knobs)
    assert both.tuned.worst_ms <= 2.0 * (1 + 1e-6)
    assert both.tuned.predicted_rms <= alone.tuned.predicted_rms * (1 + 1e-9)
    assert both.evaluations > alone.evaluations


@pytest.mark.slow
def test_tuning_on_a_local_cluster_gives_the_in_process_result(scenario) -> None:
    """The SLSQP starts run as tasks: the same searches on 2 Dask workers as in-process."""
    from fsm_analysis.cluster import open_backend, parse_cluster

    unc = dataclasses.replace(load_uncertainty('model-error'), mode_hz=None)
    problem = at.Problem(
        scenario=scenario,
        mode='pid',
        bounds=at.Bounds(ms=2.2),
        spectrum=at.scenario_spectrum(scenario),
        plants=at.plant_set(scenario, unc, variants=2, sample_seed=3),
        screen=4,
        starts=2,
    )
    here = at.tune(problem)
    with open_backend(parse_cluster('local:2')) as backend:
        there = at.tune(problem, backend=backend)
    assert there.values == here.values
    assert there.tuned.predicted_rms == here.tuned.predicted_rms
    assert there.evaluations == here.evaluations
    assert there.tuned.worst_ms <= 2.2 * (1 + 1e-6)


@pytest.mark.slow
def test_worst_case_bound_holds_on_every_plant_of_the_set(scenario) -> None:
    unc = dataclasses.replace(load_uncertainty('model-error'), mode_hz=None)
    plants = at.plant_set(scenario, unc, variants=3, sample_seed=7)
    bound = 2.6
    problem = at.Problem(
        scenario=scenario,
        mode='arc',
        bounds=at.Bounds(ms=bound),
        spectrum=at.scenario_spectrum(scenario),
        plants=plants,
        screen=6,
        starts=1,
    )
    result = at.tune(problem)
    ctl = problem.controller(result.values)
    tuned = scenario.with_(controller=ctl)
    # frequency domain, exact margins and eigenvalues of each loop
    for cfg in plants.configs:
        an = loop_analysis(tuned.with_(plant=cfg), 'arc')
        assert an.stable
        assert an.margins().ms <= bound * (1 + 1e-6)
    # time domain: every plant of the set as one lane, under the paper's vibration
    n = 2500
    lanes = len(plants.configs)
    accel = vibration_disturbance(
        scenario.vibration,
        Coupling(gain=scenario.plant.coupling),
        dt=scenario.dt,
        n_steps=n,
        seeds=[0],
    )
    trace = simulate(
        controller=ctl,
        plant=scenario.plant,
        n_steps=n,
        seeds=[0] * lanes,
        disturbance=np.repeat(accel, lanes, axis=1),
        lane_plants=list(plants.configs),
    )
    ok = bounded_lanes(trace.error[500:], trace.command[500:], scenario.plant.command_limit)
    assert ok.all(), [plants.labels[j] for j in np.nonzero(~ok)[0]]
    assert result.tuned.worst_ms <= bound * (1 + 1e-6)


@pytest.mark.slow
def test_the_params_file_loads_with_the_tuned_gains(tmp_path: Path, scenario, capsys) -> None:
    from fsm_bringup.paramfile import read_ros_yaml, to_ros_yaml

    out = tmp_path / 'dob.yaml'
    js = tmp_path / 'dob.json'
    rc = main(
        [
            'tune',
            '--mode',
            'dob',
            '--uncertainty',
            'none',
            '--seeds',
            '1',
            '--duration',
            '0.5',
            '--starts',
            '1',
            '--out',
            str(out),
            '--json',
            str(js),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert 'fsm-ctl mode dob' in text
    flat = read_ros_yaml(out)['controller']
    # the format of the launcher's parameter files, byte for byte (comments aside)
    body = ''.join(line for line in out.read_text().splitlines(True) if not line.startswith('#'))
    assert body == to_ros_yaml({'controller': flat}, 'fsm')
    cfg = config_from_params(flat, base=scenario.controller)
    import json

    doc = json.loads(js.read_text())
    assert cfg.mode == 'dob'
    assert isinstance(flat['dob.q_order'], int)
    assert flat['dob.q_order'] in at.Q_ORDERS
    assert cfg.section('dob').q_cutoff_hz == pytest.approx(
        doc['tuned']['values']['dob.q_cutoff_hz']
    )
    assert cfg.section('dob').q_order == doc['tuned']['values']['dob.q_order']
    assert doc['tuned']['predicted_rms'] <= doc['design']['predicted_rms']
    assert doc['tuned']['worst']['ms'] <= 2.0 * (1 + 1e-6)
    assert doc['tuned']['simulated_rms'] > 0


def test_bag_spectrum_matches_the_profile(tmp_path: Path, scenario) -> None:
    from fsm_analysis.synthetic import write_trace_bag
    from fsm_vibration import VibrationSource

    n = 2**14
    accel = VibrationSource(config=scenario.vibration, dt=scenario.dt, n_axes=2).generate(n).mirror
    trace = simulate(controller=scenario.controller, plant=scenario.plant, n_steps=n, seeds=[0])
    bag = write_trace_bag(tmp_path / 'vib', trace, accel=accel)
    spec = at.bag_spectrum(bag, scenario)
    want = at.scenario_spectrum(scenario)
    assert spec.rms == pytest.approx(want.rms, rel=0.1)
    k2 = float(np.mean(np.asarray(scenario.plant.coupling) ** 2))
    f = want.f_hz
    band = (f > 10) & (f < 200)
    ratio = np.trapezoid(spec.psd[band], f[band]) / np.trapezoid(
        k2 * mirror_accel_psd(scenario.vibration, f[band]), f[band]
    )
    assert ratio == pytest.approx(1.0, rel=0.15)


def test_bounds_are_validated() -> None:
    with pytest.raises(ScenarioError, match='--ms must be > 1'):
        at.Bounds(ms=1.0)
    with pytest.raises(ScenarioError, match='--pm'):
        at.Bounds(pm_deg=200.0)


@pytest.mark.parametrize(
    ('args', 'needle'),
    [
        (['--mode', 'lqr'], 'unknown mode'),
        (['--mode', 'arc', '--ms', '1'], '--ms must be > 1'),
        (['--mode', 'arc', '--ms', '-2'], '--ms'),
        (['--mode', 'arc', '--variants', '-1'], '--variants'),
        (['--mode', 'arc', '--ms', '1.01'], 'cannot meet Ms <= 1.01'),
        (['--mode', 'arc', '--disturbance', 'no-such-profile'], 'unknown vibration profile'),
        (['--mode', 'arc', '--disturbance', 'missing.mcap'], 'no bag'),
    ],
)
def test_bad_inputs_get_one_line_and_exit_2(tmp_path: Path, capsys, args, needle) -> None:
    rc = main(
        [
            'tune',
            '--uncertainty',
            'none',
            '--seeds',
            '0',
            '--starts',
            '1',
            *args,
            '--out',
            str(tmp_path / 'p.yaml'),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1, err
    assert needle in err[0]
    assert not (tmp_path / 'p.yaml').exists()
