"""The plant's exact period model against python-control on the same continuous system."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_plant_sim import MirrorPlant, PlantConfig, Resonance, SensorConfig, TransferModel
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.model import linear_plant, true_transfer

DT = 2e-4
QUIET = SensorConfig(noise_rms=0.0, latency_samples=0)


def _step_response(cfg: PlantConfig, n: int) -> np.ndarray:
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    out = np.empty(n)
    for k in range(n):
        out[k] = plant.theta[0, 0]
        plant.step(np.ones((1, 2)))
    return out


def test_step_response_equals_python_control_zoh() -> None:
    cfg = PlantConfig(sensor=QUIET, command_latency_samples=0)
    n = 6000  # 1.2 s: the lightly damped mirror (time constant 61 ms) has settled
    ours = _step_response(cfg, n)
    g = control.c2d(control.tf([455.0], [1.0, 32.5, 77000.0]), DT, 'zoh')
    _, ref = control.forced_response(g, np.arange(n) * DT, np.ones(n))
    assert np.max(np.abs(ours - ref)) < 1e-12
    # DC gain of eq. (1): 455000/77000 mrad/V
    assert ours[-1] == pytest.approx(455.0 / 77000.0, rel=1e-4)


def test_latencies_shift_the_measurement() -> None:
    cfg = PlantConfig(
        sensor=SensorConfig(noise_rms=0.0, latency_samples=3), command_latency_samples=2
    )
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    base = PlantConfig(sensor=QUIET, command_latency_samples=0)
    ref = _step_response(base, 300)
    meas = np.empty(300)
    theta = np.empty(300)
    for k in range(300):
        meas[k] = plant.measured[0, 0]
        theta[k] = plant.theta[0, 0]
        plant.step(np.ones((1, 2)))
    assert np.max(np.abs(theta[2:] - ref[:-2])) < 1e-15 + 1e-12 * np.max(np.abs(ref))
    assert np.max(np.abs(meas[5:] - ref[:-5])) < 1e-12 * np.max(np.abs(ref)) + 1e-18


def test_resonance_near_44_hz() -> None:
    lp = linear_plant(PlantConfig(sensor=QUIET, command_latency_samples=0), DT)
    f = np.linspace(30.0, 60.0, 3001)
    h = np.abs(lp.frequency_response(f, inp='u', out='theta'))
    f_peak = f[int(np.argmax(h))]
    wn = math.sqrt(77000.0)
    zeta = 32.5 / (2 * wn)
    expected = wn * math.sqrt(1 - 2 * zeta**2) / (2 * math.pi)  # peak of |G|, ~44.0 Hz
    assert f_peak == pytest.approx(expected, abs=0.05)
    assert 43.5 < f_peak < 44.5
    g = control.c2d(control.tf([455.0], [1.0, 32.5, 77000.0]), DT, 'zoh')
    ref = np.abs(g(np.exp(2j * np.pi * f * DT)))
    assert np.max(np.abs(h - ref) / ref) < 1e-9


def test_extra_resonance_and_errors_match_python_control() -> None:
    cfg = PlantConfig(
        sensor=SensorConfig(noise_rms=0.0, latency_samples=0, bandwidth_hz=3000.0),
        command_latency_samples=0,
        gain_error=0.2,
        damping_error=-0.3,
        stiffness_error=0.1,
        resonances=(Resonance(f_hz=900.0, zeta=0.02),),
    )
    num, den = true_transfer(cfg)
    wr = 2 * math.pi * 900.0
    ws = 2 * math.pi * 3000.0
    expect = control.tf([455.0 * 1.2], [1.0, 32.5 * 0.7, 77000.0 * 1.1]) * control.tf(
        [wr * wr], [1.0, 2 * 0.02 * wr, wr * wr]
    )
    assert np.allclose(
        np.polyval(num, 1j * 100) / np.polyval(den, 1j * 100), expect(1j * 100), rtol=1e-12
    )
    sensor = control.tf([ws], [1.0, ws])
    g = control.c2d(expect * sensor, DT, 'zoh')
    lp = linear_plant(cfg, DT)
    f = np.geomspace(1.0, 2400.0, 400)
    h = lp.frequency_response(f, inp='u', out='y')
    ref = g(np.exp(2j * np.pi * f * DT))
    assert np.max(np.abs(h - ref) / np.abs(ref)) < 1e-7


@settings(max_examples=25, deadline=None)
@given(delay_samples=st.floats(0.0, 3.0))
def test_fractional_delay_is_exact(delay_samples: float) -> None:
    """A delay of m + f samples: the response is the continuous step response shifted by it."""
    tau = delay_samples * DT
    cfg = PlantConfig(model=TransferModel(delay_s=tau), sensor=QUIET, command_latency_samples=0)
    n = 200
    ours = _step_response(cfg, n)
    t = np.arange(n) * DT - tau
    sys_c = control.tf([455.0], [1.0, 32.5, 77000.0])
    tt = np.linspace(0.0, n * DT, 20001)
    _, yc = control.step_response(sys_c, tt)
    ref = np.where(t > 0, np.interp(np.clip(t, 0, None), tt, yc), 0.0)
    assert np.max(np.abs(ours - ref)) < 2e-5 * np.max(np.abs(ref)) + 1e-12


def test_substep_disturbance_equals_finer_simulation() -> None:
    """A disturbance given per sub-step = the same plant simulated at the sub-step rate."""
    cfg = PlantConfig(sensor=QUIET, command_latency_samples=0, substeps=4)
    fine = PlantConfig(sensor=QUIET, command_latency_samples=0, substeps=1)
    rng = np.random.default_rng(1)
    d = rng.standard_normal((100, 4))
    coarse = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    dense = MirrorPlant(config=fine, dt=DT / 4, seeds=(0,))
    for k in range(100):
        coarse.step(np.zeros((1, 2)), np.broadcast_to(d[k][:, None, None], (4, 1, 2)))
        for j in range(4):
            dense.step(np.zeros((1, 2)), np.full((1, 2), d[k, j]))
        assert coarse.theta[0, 0] == pytest.approx(dense.theta[0, 0], rel=1e-9, abs=1e-18)


def test_bad_configs_are_rejected() -> None:
    with pytest.raises(PlantError, match='strictly proper'):
        TransferModel(num=(1.0, 2.0, 3.0), den=(1.0, 2.0, 3.0))
    with pytest.raises(PlantError, match='latency_samples'):
        SensorConfig(latency_samples=-1)
    with pytest.raises(PlantError, match='noise_rms'):
        SensorConfig(noise_rms=math.nan)
    with pytest.raises(PlantError, match='coupling'):
        PlantConfig(coupling=(1.0,))  # type: ignore[arg-type]
    with pytest.raises(PlantError, match='substeps'):
        PlantConfig(substeps=0)
    with pytest.raises(PlantError, match='dt'):
        linear_plant(PlantConfig(), 0.0)
