"""System identification (issue 7): sweeps of the simulator, fits, refinement, outputs."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from fsm_analysis.scenario import load_scenario
from fsm_analysis.sysid import (
    IdentifiedModel,
    SimulatedSweep,
    SweepRecord,
    SysIdOptions,
    discrete_response,
    estimate_frf,
    identify,
    levy_sk,
    loop_margins,
    params_yaml,
    relative_errors,
    result_dict,
    simulate_sweep,
)
from fsm_analysis.sysid.bag import read_sweep_bag, write_sweep_bag
from fsm_control import LoopAnalysis, LoopConfig, NominalModel, create, nominal_plant
from fsm_control.laws.excitation import ExciteConfig
from fsm_control.nominal import DEFAULT_MODEL
from fsm_control.parameters import config_from_params
from fsm_plant_sim.config import Resonance
from fsm_plant_sim.parameters import plant_config_from_params

SCENARIO = load_scenario('paper-static')  # equation (1), 5 kHz, sensor noise 1.62 urad RMS
TRUE = (455000.0, 32.5, 77000.0)


@pytest.fixture(scope='module')
def sweep() -> SimulatedSweep:
    """8 s open-loop white-noise sweep of the equation (1) plant, with sensor noise."""
    return simulate_sweep(duration_s=8.0)


@pytest.fixture(scope='module')
def noisy_closed_loop() -> SimulatedSweep:
    """Closed-loop sweep with 30x the sensor noise: where the estimator matters."""
    plant = dataclasses.replace(
        SCENARIO.plant, sensor=dataclasses.replace(SCENARIO.plant.sensor, noise_rms=5e-5)
    )
    return simulate_sweep(
        plant=plant, excite=ExciteConfig(closed_loop=True, amplitude=0.5), duration_s=6.0
    )


def _coefficients(m: IdentifiedModel) -> tuple[float, float, float]:
    return m.num[0], m.den[1], m.den[2]


def _margins_close(fitted: NominalModel) -> tuple[float, float]:
    """|dGM| [dB], |dPM| [deg] of the default controller on the fitted vs the true model."""
    loop = LoopConfig()
    law = create('pid', loop=loop, shape=(1,))
    true = LoopAnalysis.of(law, nominal_plant(DEFAULT_MODEL, loop.dt)).margins()
    fit = LoopAnalysis.of(law, nominal_plant(fitted, loop.dt)).margins()
    return (
        abs(fit.gain_margin_db - true.gain_margin_db),
        abs(fit.phase_margin_deg - true.phase_margin_deg),
    )


def test_identifies_equation_1_from_a_simulated_sweep(sweep: SimulatedSweep) -> None:
    res = identify(sweep.record)
    assert 'S_uy / S_uu' in res.frf.estimator
    for name, model in (('frequency fit', res.fit.frequency_fit), ('refined', res.model)):
        for got, want in zip(_coefficients(model), TRUE, strict=True):
            assert got == pytest.approx(want, rel=0.02), name
        assert model.damping == pytest.approx(DEFAULT_MODEL.zeta, rel=0.10), name
    # Model form: continuous, highest power first, monic, V -> mrad.
    assert res.model.den[0] == 1.0
    assert res.model.unit_rad == 1e-3
    dgm, dpm = _margins_close(res.controller_model)
    print(f'margins: |dGM| = {dgm:.4f} dB, |dPM| = {dpm:.4f} deg')
    assert dgm < 1.0
    assert dpm < 3.0
    # The differential feedback designed on the fit gives the paper's 0.7 on the true model.
    alpha = res.feedback.alpha
    true_den = DEFAULT_MODEL.compensated_den(alpha)
    assert true_den[1] / (2 * math.sqrt(true_den[2])) == pytest.approx(0.7, rel=0.02)
    assert res.feedback.damping_after == pytest.approx(0.7)


def test_chirp_sweep_identifies_equation_1() -> None:
    sw = simulate_sweep(excite=ExciteConfig(signal='chirp', period_s=5.0), duration_s=5.0)
    res = identify(sw.record)
    for got, want in zip(_coefficients(res.model), TRUE, strict=True):
        assert got == pytest.approx(want, rel=0.02)


def test_closed_loop_uses_the_excitation_and_beats_the_direct_estimate(
    noisy_closed_loop: SimulatedSweep,
) -> None:
    rec = noisy_closed_loop.record
    assert rec.closed_loop
    res = identify(rec)
    assert 'S_ry / S_ru' in res.frf.estimator
    for got, want in zip(_coefficients(res.model), TRUE, strict=True):
        assert got == pytest.approx(want, rel=0.02)
    # The direct H1 on closed-loop data is biased by the noise the feedback puts into u.
    indirect = estimate_frf(rec, nperseg=4096, skip=1000)
    direct = estimate_frf(dataclasses.replace(rec, closed_loop=False), nperseg=4096, skip=1000)
    f = indirect.f_hz
    g = discrete_response(noisy_closed_loop.truth, f, rec.dt, 2)
    low = (f >= 1.0) & (f <= 10.0)
    err_i = float(np.median(np.abs(indirect.response[low] / g[low] - 1)))
    err_d = float(np.median(np.abs(direct.response[low] / g[low] - 1)))
    print(f'median error 1-10 Hz: indirect {err_i:.3f}, direct {err_d:.3f}')
    assert err_i < 0.5 * err_d


@pytest.mark.parametrize(
    ('case', 'change'),
    [
        ('resonance 300 Hz', {'resonances': (Resonance(f_hz=300.0, zeta=0.05),)}),
        ('delay 0.3 ms', {'delay_s': 3e-4}),
    ],
)
def test_time_domain_refinement_lowers_the_fit_error(case: str, change: dict) -> None:
    """A true plant the second-order model cannot hold: the refinement still improves it."""
    plant = SCENARIO.plant
    if 'delay_s' in change:
        plant = dataclasses.replace(plant, model=dataclasses.replace(plant.model, **change))
    else:
        plant = dataclasses.replace(plant, **change)
    sw = simulate_sweep(plant=plant, duration_s=5.0)
    res = identify(sw.record)
    before, after = res.fit.time_error_before, res.fit.time_error_after
    print(f'{case}: time-domain fit error {before:.3f} % -> {after:.3f} % after refinement')
    assert after < before
    assert res.fit.refined_by_time_domain
    # The richer model the options allow fits far better still.
    richer = SysIdOptions(fit_delay=True) if 'delay_s' in change else SysIdOptions(order=4)
    res2 = identify(sw.record, richer)
    print(
        f'{case}, {richer.order}th order/delay {richer.fit_delay}: {res2.fit.time_error_after:.3f} %'
    )
    assert res2.fit.time_error_after < 0.5 * after
    if 'delay_s' in change:
        assert res2.model.delay_s == pytest.approx(3e-4, rel=0.05)
    else:
        wn = sorted(abs(p) for p in res2.model.poles)
        assert wn[-1] / (2 * math.pi) == pytest.approx(300.0, rel=0.05)
    # The controller still gets a second-order model; the plant the full one.
    assert res2.controller_fit.refined.is_nominal()


def test_outputs_load_into_the_plant_simulator_and_the_controller(
    sweep: SimulatedSweep, tmp_path: Path
) -> None:
    res = identify(sweep.record)
    doc = yaml.safe_load(params_yaml(res, namespace='fsm'))
    plant = plant_config_from_params(doc['/fsm/plant_sim']['ros__parameters'])
    assert plant.model.num == res.model.num
    assert plant.model.den == res.model.den
    ctl = config_from_params(doc['/fsm/controller']['ros__parameters'])
    assert ctl.loop.model.num == res.controller_model.num
    assert ctl.loop.feedback.alpha == pytest.approx(res.feedback.alpha)
    data = result_dict(res)
    assert data['model']['num'] == list(res.model.num)
    assert data['model']['den'][0] == 1.0
    assert data['params']['controller']['model.den'] == list(res.controller_model.den)


def test_bag_round_trip_gives_the_same_identification(
    sweep: SimulatedSweep, tmp_path: Path
) -> None:
    bag = write_sweep_bag(sweep.trace, tmp_path / 'sweep')
    rec = read_sweep_bag(bag)
    assert rec.dt == pytest.approx(sweep.record.dt)
    assert np.array_equal(rec.command, sweep.record.command)
    assert np.array_equal(rec.measured, sweep.record.measured)
    assert rec.excitation is not None
    assert not rec.closed_loop
    a = identify(sweep.record).model
    b = identify(rec).model
    for x, y in zip(_coefficients(a), _coefficients(b), strict=True):
        assert x == pytest.approx(y, rel=1e-3)


def test_levy_sk_recovers_an_exact_rational_response() -> None:
    f = np.linspace(1.0, 1000.0, 400)
    truth = IdentifiedModel(num=(455000.0,), den=(1.0, 32.5, 77000.0))
    num, den = levy_sk(f, truth.response(f), np.ones_like(f), order=2, zeros=0)
    assert num[0] == pytest.approx(455000.0, rel=1e-6)
    assert den == pytest.approx([1.0, 32.5, 77000.0], rel=1e-6)


def test_margins_helper_uses_the_default_controller() -> None:
    m = loop_margins(DEFAULT_MODEL)
    assert m.phase_margin_deg == pytest.approx(52.57, abs=0.1)


def test_unexcited_axis_is_left_out_and_noted() -> None:
    sw = simulate_sweep(excite=ExciteConfig(axes='tip'), duration_s=3.0)
    res = identify(sw.record)
    assert res.axes == ('tip',)
    assert any('tilt' in n for n in res.notes)
    assert relative_errors(res.model, sw.truth)['b1'] == pytest.approx(0.0, abs=0.02)


def test_record_validation() -> None:
    with pytest.raises(Exception, match='same'):
        SweepRecord(dt=1e-3, command=np.zeros((10, 2)), measured=np.zeros((9, 2)))
    with pytest.raises(Exception, match='non-finite'):
        SweepRecord(dt=1e-3, command=np.full((10, 2), np.nan), measured=np.zeros((10, 2)))


@pytest.mark.parametrize(
    'model',
    [
        IdentifiedModel(num=(455000.0,), den=(1.0, 32.5, 77000.0)),
        IdentifiedModel(num=(455000.0,), den=(1.0, 32.5, 77000.0), delay_s=3.3e-4),
        IdentifiedModel(num=(1e3, 455000.0), den=(1.0, 32.5, 77000.0), delay_s=1e-4),
        IdentifiedModel(
            num=(455000.0 * 3.2e7,), den=tuple(np.polymul([1, 32.5, 77000.0], [1, 226.0, 3.2e7]))
        ),
    ],
)
@pytest.mark.parametrize('latency', [0, 2])
def test_exact_discrete_model_is_the_simulators(model: IdentifiedModel, latency: int) -> None:
    """The identification's period model equals `fsm_plant_sim.linear_plant` (what it loads)."""
    from fsm_analysis.sysid.discrete import _plant_config, simulate_output
    from fsm_plant_sim.model import linear_plant

    dt = 2e-4
    lp = linear_plant(_plant_config(model, latency), dt)
    f = np.linspace(0.5, 2400.0, 200)
    ref = lp.frequency_response(f, inp='u', out='y')
    assert np.allclose(discrete_response(model, f, dt, latency), ref, rtol=1e-9, atol=0)
    u = np.random.default_rng(0).normal(size=(1500, 1))
    u -= u.mean()
    x = np.zeros(lp.n_states)
    y = np.empty(1500)
    for k in range(1500):
        y[k] = lp.C[0] @ x
        x = lp.A @ x + lp.B[:, 0] * u[k, 0]
    assert np.allclose(
        simulate_output(model, u, dt, latency)[:, 0], y, rtol=0, atol=1e-9 * np.abs(y).max()
    )


def test_bag_reader_cuts_the_excite_stretch(tmp_path: Path) -> None:
    """pid -> excite -> pid in one bag: the record is the excite stretch, identified as such."""
    from fsm_analysis.engine import simulate

    ctl = SCENARIO.controller
    trace = simulate(
        controller=ctl,
        plant=SCENARIO.plant,
        n_steps=8000,
        seeds=(0,),
        schedule=[(1000, 'excite'), (7500, 'pid')],
    )
    rec = read_sweep_bag(write_sweep_bag(trace, tmp_path / 'mixed'))
    assert rec.n_samples == 6500
    assert np.array_equal(rec.command, trace.command[1000:7500, 0, :])
    assert any('used samples 1000..7499' in n for n in rec.notes)
    res = identify(rec)
    assert res.model.den[1] == pytest.approx(32.5, rel=0.02)
