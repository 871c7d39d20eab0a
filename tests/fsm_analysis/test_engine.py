"""The offline engine: against the frequency-domain prediction, determinism, Parseval."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fsm_analysis.engine import simulate, vibration_disturbance
from fsm_analysis.metrics import spectrum
from fsm_analysis.prediction import predict
from fsm_analysis.scenario import load_scenario
from fsm_vibration import Coupling


def _run(mode: str, seeds: tuple[int, ...], seconds: float, condition: str = 'vibration'):
    sc = load_scenario(f'paper-{condition}')
    n = round(seconds / sc.dt)
    dist = None
    if sc.vibration is not None:
        dist = vibration_disturbance(
            sc.vibration, Coupling(gain=sc.plant.coupling), dt=sc.dt, n_steps=n, seeds=seeds
        )
    ctl = replace(sc.controller, mode=mode)
    trace = simulate(controller=ctl, plant=sc.plant, n_steps=n, seeds=seeds, disturbance=dist)
    return sc, trace


@pytest.mark.slow
@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
def test_engine_rms_matches_frequency_domain_prediction(mode: str) -> None:
    """Time-domain RMS (8 seeds x 2 axes x 12 s) vs |H_de|^2 S_d + |H_ne|^2 S_n, within 5 %."""
    seeds = tuple(range(8))
    sc, trace = _run(mode, seeds, 13.0)
    e = trace.error[round(1.0 / sc.dt) :]
    rms = math.sqrt(float(np.mean(e * e)))
    assert rms == pytest.approx(predict(sc, mode).rms, rel=0.05)


def test_static_rms_matches_noise_prediction() -> None:
    sc, trace = _run('pid', (0, 1), 4.0, condition='static')
    e = trace.error[1000:]
    assert math.sqrt(float(np.mean(e * e))) == pytest.approx(predict(sc, 'pid').rms, rel=0.03)


def test_same_seed_same_numbers_and_parseval() -> None:
    _, a = _run('arc', (5,), 1.0)
    _, b = _run('arc', (5,), 1.0)
    assert np.array_equal(a.measured, b.measured)
    assert np.array_equal(a.command, b.command)
    _, c = _run('arc', (6,), 1.0)
    assert not np.array_equal(a.measured, c.measured)
    x = a.error[:, 0, 0]
    sp = spectrum([x], a.dt)
    assert sp.cumulative_rms[-1] == pytest.approx(math.sqrt(float(np.mean(x * x))), rel=1e-9)


def test_mode_schedule_switches_at_the_sample() -> None:
    sc = load_scenario('paper-static')
    trace = simulate(
        controller=sc.controller,
        plant=sc.plant,
        n_steps=300,
        seeds=(0,),
        schedule=[(100, 'dob'), (200, 'arc')],
    )
    assert trace.mode_ids[99] == 0
    assert trace.mode_ids[100] == 1
    assert trace.mode_ids[200] == 2
    du = np.abs(np.diff(trace.command[:, 0, 0]))
    assert du[99] <= 1.5 * np.max(np.delete(du, [99, 199]))
