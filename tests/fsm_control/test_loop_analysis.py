"""Loop analysis: the plant model, margins against python-control, the closed-loop transfers.

The independent plant is built with python-control alone: c2d(ZOH) of the continuous state
space of k / (s^2 + b1 s + b0) (outputs angle and velocity), times one-sample delays for the
command and the measurement.

python-control's `stability_margins` on these loops needs care:
- Its default 'poly' method roots polynomials in z of the loop transfer function; at 5 kHz with
  dynamics down to a few Hz (poles near z = 1) that is badly conditioned and returns nonsense
  (e.g. a gain margin at w = 0 for a loop with an integrator). So the loop is given as an FRD
  computed from the state-space model on a dense grid (python-control evaluates it exactly),
  and python-control finds the crossings on it (`brentq` on its spline).
- It returns the gain margin closest to 1 in the log sense and the phase margin smallest in
  magnitude, like `fsm_control.lti.margins`; frequencies are in rad/s.
"""

from __future__ import annotations

import dataclasses
import math

import control as ct
import numpy as np
import pytest

from fsm_control import LoopAnalysis, LoopConfig, VelocityConfig, create
from fsm_control.loop_analysis import nominal_plant

BASE = LoopConfig()
LOOPS = {
    'default': BASE,
    # derivative on the velocity estimate, with a velocity filter other than the D filter
    'd_on_velocity': dataclasses.replace(
        BASE,
        pid=dataclasses.replace(BASE.pid, d_source='velocity'),
        velocity=VelocityConfig(cutoff_hz=2000.0),
    ),
    'measured_velocity': dataclasses.replace(BASE, velocity=VelocityConfig(source='measured')),
}


def independent_plant(loop: LoopConfig) -> tuple[ct.StateSpace, ct.StateSpace, ct.StateSpace]:
    """(u -> y, u -> v, d -> y) of the nominal mirror with 1 + 1 samples of latency."""
    m, dt = loop.model, loop.dt
    k = m.num[0] * m.unit_rad
    cont = ct.ss([[0.0, 1.0], [-m.den[2], -m.den[1]]], [[0.0], [k]], np.eye(2), np.zeros((2, 1)))
    gd = ct.c2d(cont, dt, 'zoh')
    delay = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt)
    return delay * gd[0, 0] * delay, delay * gd[1, 0] * delay, delay * gd[0, 0]


def python_control_margins(law, loop: LoopConfig) -> tuple[float, ...]:
    k = __import__('fsm_control').linearize(law)
    dt = loop.dt
    p_y, p_v, _ = independent_plant(loop)
    col = {name: i for i, name in enumerate(k.inputs)}
    k_y = ct.ss(k.A, k.B[:, [col['y']]], k.C, k.D[:, [col['y']]], dt)
    gain = -(k_y * p_y)  # the loop broken at the plant input, negative feedback
    if 'v' in col:
        gain = gain - ct.ss(k.A, k.B[:, [col['v']]], k.C, k.D[:, [col['v']]], dt) * p_v
    w = 2 * np.pi * np.geomspace(0.01, 0.5 / dt * (1 - 1e-6), 5000)
    gm, pm, sm, wpc, wgc, _ = ct.stability_margins(ct.frd(gain, w))
    return gm, pm, 1.0 / sm, wpc / (2 * np.pi), wgc / (2 * np.pi)


@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
@pytest.mark.parametrize('loop_name', list(LOOPS))
def test_margins_agree_with_python_control(mode, loop_name) -> None:
    loop = LOOPS[loop_name]
    law = create(mode, loop=loop, shape=(1,))
    ours = LoopAnalysis.of(law, nominal_plant(loop.model, loop.dt)).margins()
    gm, pm, ms, f_pc, f_gc = python_control_margins(law, loop)
    assert ours.gain_margin == pytest.approx(gm, rel=0.01)
    assert ours.phase_margin_deg == pytest.approx(pm, abs=0.5)
    assert ours.f_phase_crossover_hz == pytest.approx(f_pc, rel=0.01)
    assert ours.f_gain_crossover_hz == pytest.approx(f_gc, rel=0.01)
    assert ours.ms == pytest.approx(ms, rel=0.01)
    # (In fact they agree to ~1e-6: both refine the crossings on the exact response.)
    assert ours.gain_margin == pytest.approx(gm, rel=1e-5)
    assert ours.phase_margin_deg == pytest.approx(pm, abs=1e-4)


def test_default_margins() -> None:
    """The numbers docs/control.md quotes (design rules of tuning.py, nominal plant)."""
    plant = nominal_plant(BASE.model, BASE.dt)
    m = {
        mode: LoopAnalysis.of(create(mode, loop=BASE, shape=(1,)), plant).margins()
        for mode in ('pid', 'dob', 'arc')
    }
    assert m['pid'].ms == pytest.approx(1.4, abs=0.003)
    assert m['dob'].ms == pytest.approx(2.0, abs=0.003)
    assert m['arc'].ms == pytest.approx(2.0, abs=0.003)
    assert m['pid'].phase_margin_deg == pytest.approx(52.6, abs=0.1)
    assert m['pid'].gain_margin_db == pytest.approx(13.4, abs=0.1)
    # The add-ons make the loop conditionally stable: the smallest gain margin is a
    # gain *reduction* (GM < 1) near the mirror resonance.
    assert m['dob'].gain_margin < 1.0
    assert m['arc'].gain_margin < 1.0


def test_nominal_plant_matches_independent_model() -> None:
    plant = nominal_plant(BASE.model, BASE.dt)
    p_y, p_v, p_dy = independent_plant(BASE)
    f = np.array([0.1, 5.0, 44.0, 300.0, 2400.0])
    h = plant.freqresp(f)
    z = np.exp(2j * np.pi * f * BASE.dt)
    iu, idist = plant.index('u', output=False), plant.index('d', output=False)
    iy, ith, iv = (plant.index(o, output=True) for o in ('y', 'theta', 'v'))
    np.testing.assert_allclose(h[:, iy, iu], p_y(z), rtol=1e-9)
    np.testing.assert_allclose(h[:, iv, iu], p_v(z), rtol=1e-9)
    np.testing.assert_allclose(h[:, iy, idist], p_dy(z), rtol=1e-9)
    np.testing.assert_allclose(h[:, ith, idist], p_dy(z) * z, rtol=1e-9)  # theta: undelayed
    np.testing.assert_allclose(h[:, ith, iu], p_y(z) * z, rtol=1e-9)
    # DC gain of eq. (1): k / b0 [mrad/V] -> rad/V
    assert abs(plant.freqresp([0.0])[0, iy, iu]) == pytest.approx(455000 / 77000 * 1e-3)


@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
def test_closed_loop_transfers_are_consistent(mode) -> None:
    plant = nominal_plant(BASE.model, BASE.dt)
    an = LoopAnalysis.of(create(mode, loop=BASE, shape=(1,)), plant)
    f = np.geomspace(1.0, 2400.0, 40)
    s, t = an.sensitivity(f), an.complementary(f)
    np.testing.assert_allclose(s + t, 1.0, atol=1e-9)
    np.testing.assert_allclose(an.noise_to_error(f, measured=True), -s, rtol=1e-7, atol=1e-9)
    # The true angle is not seen through the measurement latency (1 sample): z T, |z T| = |T|.
    z = np.exp(2j * np.pi * f * BASE.dt)
    np.testing.assert_allclose(an.noise_to_error(f, measured=False), z * t, rtol=1e-7, atol=1e-9)
    p_yd = plant.freqresp(f)[:, plant.index('y', output=True), plant.index('d', output=False)]
    np.testing.assert_allclose(an.disturbance_to_error(f), -p_yd * s, rtol=1e-7)
    # Reference: e = r - P_yu u with u = K_r r - L-feedback: e / r = 1 - P_yu K_r S.
    k_r = an.law.freqresp(f)[:, 0, an.law.index('r', output=False)]
    p_yu = plant.freqresp(f)[:, plant.index('y', output=True), plant.index('u', output=False)]
    expected = 1.0 - p_yu * k_r * s
    np.testing.assert_allclose(an.transfer(f, inp='r', out='e_meas'), expected, rtol=1e-7)
    assert an.stable
    # The closed loop's poles are those of 1 + L = 0: a pole of the closed loop makes S = 0...
    # checked the other way round: python-control's feedback of the same loop has the same poles.
    k_ss = an.law
    p_y, _, _ = independent_plant(BASE)
    k_y = ct.ss(k_ss.A, k_ss.B[:, [0]], k_ss.C, k_ss.D[:, [0]], BASE.dt)
    closed = ct.feedback(-k_y * p_y, 1)
    ours = np.sort_complex(an.closed.poles())
    theirs = np.sort_complex(closed.poles())
    # Same spectrum up to the uncontrollable/unobservable poles at 0 of the larger realization.
    big = [p for p in ours if abs(p) > 1e-6]
    for p in big:
        assert np.min(np.abs(theirs - p)) < 1e-6 * max(1.0, abs(p))


def test_error_rms_predicts_a_noise_simulation(mirror_cls, sim) -> None:
    """White sensor noise sigma: one-sided PSD 2 sigma^2 dt; the true-angle error is T n."""
    sigma, n = 1.5e-6, 20_000
    law = create('pid', loop=BASE, shape=(8,))
    noise = sigma * np.random.default_rng(7).standard_normal((n, 8))
    run = sim(law.step, mirror_cls(BASE.model, BASE.dt, (8,)), n, noise=noise)
    measured_rms = math.sqrt(float(np.mean(run.theta[1000:] ** 2)))
    an = LoopAnalysis.of(create('pid', loop=BASE, shape=(1,)), nominal_plant(BASE.model, BASE.dt))
    f = np.linspace(0.0, 2500.0, 20001)
    predicted = an.error_rms(f, noise_psd=2 * sigma**2 * BASE.dt, measured=False)
    assert measured_rms == pytest.approx(predicted, rel=0.03)  # 8 x 19000 samples
    # Measured error r - y - n = -S n: the RMS of the error the law sees.
    e_meas = -(run.y[1000:])
    predicted_meas = an.error_rms(f, noise_psd=2 * sigma**2 * BASE.dt, measured=True)
    assert math.sqrt(float(np.mean(e_meas**2))) == pytest.approx(predicted_meas, rel=0.03)
