"""The feedforward study: its bound, its loop, its identification, and results against them."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import signal

from fsm_analysis import ff_study as fs
from fsm_analysis.cli.sysid import main as sysid_main
from fsm_analysis.engine import base_motion, simulate
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.sysid.path_fit import identify_disturbance_path, write_disturbance_bag
from fsm_control.parameters import config_from_params


def test_wiener_residual_finds_a_known_causal_filter() -> None:
    rng = np.random.default_rng(0)
    n = 20000
    z = signal.lfilter([1.0], [1.0, -0.9], rng.standard_normal(n))
    h = signal.lfilter([0.0, 1.0], [1.0, -1.5, 0.7], np.r_[1.0, np.zeros(399)])  # a loop
    f_true = np.array([0.5, -0.3, 0.1])
    noise = 1e-3 * rng.standard_normal(n)
    # the error without feedforward that this F would cancel exactly, plus noise
    e0 = -np.convolve(np.convolve(z, f_true)[:n], h)[:n] + noise
    res = fs.wiener_residual(e0, z, h, start=1000, taps=16)
    assert np.sqrt(np.mean(res**2)) == pytest.approx(np.sqrt(np.mean(noise[1000:] ** 2)), rel=0.02)


def test_the_feedforward_loop_is_the_disturbance_loop_one_command_latency_later() -> None:
    sc = fs.study_cases(['paper-vibration'])[0].scenario
    assert sc.plant.command_latency_samples == 1
    for mode in ('pid', 'arc'):
        h_ff = fs.impulse_response(
            fs.feedforward_loop(sc, mode).closed, inp='d', out='e_meas', n=3000
        )
        h_d = fs.impulse_response(loop_analysis(sc, mode).closed, inp='d', out='e_meas', n=3000)
        np.testing.assert_allclose(h_ff[1:], h_d[:-1], rtol=1e-9, atol=1e-15)
        assert h_ff[0] == 0.0


def test_coherence_of_the_partial_scenario_is_what_it_states() -> None:
    case = fs.study_cases(['ff-partial-coherence'])[0]
    assert case.coherence == pytest.approx(0.9, abs=1e-4)
    # and the run says so: coherence of the reading with the disturbance in the band
    sc = case.scenario
    n = 25000
    motion = base_motion(sc.vibration, dt=sc.dt, n_steps=n, seeds=(0,))
    tr = simulate(controller=sc.controller, plant=sc.plant, n_steps=n, seeds=(0,), base=motion)
    f, c = signal.coherence(
        tr.accel[1:, 0, 0], tr.disturbance[:-1, 0, 0], fs=1 / sc.dt, nperseg=2048
    )
    band = (f > 10) & (f < 60)
    assert np.mean(c[band]) == pytest.approx(0.9, abs=0.03)


def _arc_run(sc, seconds: float = 6.0):
    """`seconds` of ARC without feedforward on seed 0 of the scenario's vibration."""
    n = round(seconds / sc.dt)
    return simulate(
        controller=sc.controller.with_updates({'mode': 'arc'}),
        plant=sc.plant,
        n_steps=n,
        seeds=(0,),
        base=base_motion(sc.vibration, dt=sc.dt, n_steps=n, seeds=(0,)),
    )


def test_the_path_identification_recovers_the_dynamic_path() -> None:
    case = fs.study_cases(['ff-dynamic-path'])[0]
    sc = case.scenario
    tr = _arc_run(sc)
    fit = identify_disturbance_path(
        accel=tr.accel[:, 0],
        measured=tr.measured[:, 0],
        command=tr.command[:, 0],
        loop=sc.controller.loop,
    )
    path = sc.plant.coupling_path
    assert path is not None
    scale = sc.plant.accelerometer.scale_error
    for axis, a in enumerate(fit.axes):
        assert a.path_hz == pytest.approx(path.f_hz, rel=0.05)
        assert a.path_zeta == pytest.approx(path.zeta, rel=0.15)
        # the reading is scaled by (1 + s): the gain per reading is k / (1 + s)
        assert a.gain == pytest.approx(sc.plant.coupling[axis] / (1 + scale[axis]), rel=0.05)
        assert a.misfit < 0.1 * a.gain_only_misfit  # a gain alone does not explain it


@pytest.mark.slow
def test_fixed_feedforward_from_fsm_sysid_of_a_recorded_bag(tmp_path: Path) -> None:
    """The loop a user runs: record a vibration run, fsm-sysid --disturbance it, load the
    parameter file it writes, and the vibration error comes down to the goal of the issue."""
    case = fs.study_cases(['paper-vibration'])[0]
    sc = case.scenario
    tr = _arc_run(sc)
    write_disturbance_bag(tr, tmp_path / 'bag')
    assert sysid_main(['--disturbance', str(tmp_path / 'bag'), '--out', str(tmp_path / 'id')]) == 0
    doc = yaml.safe_load((tmp_path / 'id' / 'feedforward.yaml').read_text())
    params = doc['/fsm/controller']['ros__parameters']
    assert params['feedforward.mode'] == 'fixed'
    summary = json.loads((tmp_path / 'id' / 'disturbance.json').read_text())
    assert summary['params'] == params
    # the controller takes the file as it is (the node's own parameter path)
    ctl = config_from_params({'mode': 'arc', **params}, base=sc.controller)
    n = tr.measured.shape[0]
    other = base_motion(sc.vibration, dt=sc.dt, n_steps=n, seeds=(1,))  # another realization
    run = simulate(controller=ctl, plant=sc.plant, n_steps=n, seeds=(1,), base=other)
    rms = float(np.sqrt(np.mean(run.error[round(1.0 / sc.dt) :] ** 2))) * 1e6
    assert rms <= 2.5, rms


@pytest.mark.slow
def test_no_result_is_below_its_bound_or_its_static_floor_and_margins_do_not_move(
    tmp_path: Path,
) -> None:
    cases = fs.study_cases(['paper-static', 'paper-vibration', 'coupling+30%'])
    study = fs.run_study(
        cases, modes=('pid', 'arc'), seeds=(0,), duration_s=4.0, settle_s=2.0, jobs=1
    )
    ff_rows = [r for r in study.results if r.feedforward != 'none']
    assert ff_rows
    for r in ff_rows:
        assert r.bound is not None
        assert r.static_rms is not None
        assert r.metrics.rms >= 0.99 * r.bound, r
        assert r.metrics.rms >= 0.99 * r.static_rms, r
        none = study.get(r.scenario, r.mode, 'none')
        assert (r.ms, r.gm_db, r.pm_deg) == (none.ms, none.gm_db, none.pm_deg)
    # the static case: feedforward on the accelerometer's noise alone costs < 5 %
    for mode in ('pid', 'arc'):
        base = study.get('paper-static', mode, 'none').metrics.rms
        for ff in ('fixed', 'adaptive'):
            assert study.get('paper-static', mode, ff).metrics.rms <= 1.05 * base
    # the report prints the checks, the JSON has the fields of the issue
    text = fs.report(study)
    assert 'BUG' not in text
    rows = fs.results_json(study)
    keys = {'scenario', 'mode', 'feedforward', 'rms', 'mean', 'max', 'ms', 'bound'}
    assert all(keys <= set(row) for row in rows)
    assert all((row['bound'] is None) == (row['feedforward'] == 'none') for row in rows)
    assert all(math.isfinite(row['rms']) for row in rows)


def test_the_report_flags_a_result_below_its_bound() -> None:
    cases = fs.study_cases(['paper-vibration'])
    study = fs.run_study(
        cases,
        modes=('pid',),
        feedforwards=('fixed',),
        designs=('model',),
        seeds=(0,),
        duration_s=1.0,
        settle_s=0.5,
        jobs=1,
    )
    r = study.get('paper-vibration', 'pid', 'fixed')
    fake = replace(
        study,
        results=tuple(replace(x, bound=10 * x.metrics.rms) if x is r else x for x in study.results),
    )
    assert 'BUG' in fs.report(fake)
