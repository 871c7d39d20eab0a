"""PID + DOB (paper section 3.2): disturbance attenuation against the loop analysis, the
observer against an independent implementation, and its warm-up at a switch.

With an exact nominal model every mode is linear for small signals, so the steady-state error
amplitude under a sinusoidal input disturbance must equal |disturbance_to_error(f)| times the
amplitude. Issue 3 asks for 5 %; the loop analysis is the exact linearization of the law, so
the check here is much tighter (1e-6), which also shows that nothing is lost in the
composition (delays, ZOH, law) of `LoopAnalysis.closed`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from fsm_control import ControllerConfig, LoopAnalysis, LoopConfig, ModeSwitcher, create
from fsm_control.laws.dob import DobConfig, q_filter
from fsm_control.loop_analysis import nominal_plant

LOOP = LoopConfig()
DT = LOOP.dt
#: Whole numbers of samples per period (500 ... 10), so that 1000 samples hold whole periods.
FREQS = np.array([10.0, 25.0, 50.0, 100.0, 200.0, 500.0])
AMP = 0.5  # V
N_SETTLE, N_MEASURE = 4000, 1000  # the slowest closed-loop pole has tau < 250 samples


def measured_gain(mode: str, mirror_cls, sim, amplitude) -> np.ndarray:
    """|e| / |d| at FREQS, from a simulation of the law against the exact nominal mirror."""
    law = create(mode, loop=LOOP, shape=(len(FREQS),))  # one lane per frequency
    k = np.arange(N_SETTLE + N_MEASURE)
    d = AMP * np.sin(2 * np.pi * FREQS[None, :] * k[:, None] * DT)
    run = sim(law.step, mirror_cls(LOOP.model, DT, (len(FREQS),)), len(k), d=d)
    assert law.stats.saturated_samples == 0
    e = -run.y[N_SETTLE:]  # measured error r - y (no noise)
    return np.array([amplitude(e[:, i], f, DT) for i, f in enumerate(FREQS)]) / AMP


@pytest.fixture(scope='module')
def gains(mirror_cls, sim, amplitude) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    plant = nominal_plant(LOOP.model, DT)
    out = {}
    for mode in ('pid', 'dob', 'arc'):
        an = LoopAnalysis.of(create(mode, loop=LOOP, shape=(1,)), plant)
        predicted = np.abs(an.disturbance_to_error(FREQS))
        out[mode] = (measured_gain(mode, mirror_cls, sim, amplitude), predicted)
    return out


@pytest.mark.parametrize('mode', ['dob', 'arc', 'pid'])
def test_sine_disturbance_gain_matches_loop_analysis(mode, gains) -> None:
    measured, predicted = gains[mode]
    np.testing.assert_allclose(measured, predicted, rtol=1e-6)
    np.testing.assert_allclose(measured, predicted, rtol=0.05)  # issue 3's criterion


@pytest.mark.parametrize('mode', ['dob', 'arc'])
def test_attenuation_factor_against_pid_matches_prediction(mode, gains) -> None:
    measured, predicted = gains[mode]
    pid_measured, pid_predicted = gains['pid']
    factor = measured / pid_measured
    np.testing.assert_allclose(factor, predicted / pid_predicted, rtol=1e-6)
    # Low frequencies are where an add-on helps (Q ~ 1 there, eq. 8; dhat' = Gamma p, eq. 16);
    # around the 44 Hz mirror resonance neither beats the PID by much (waterbed).
    assert factor[0] < 0.25
    assert factor[1] < 0.5
    assert factor[2] > 0.6


def test_dob_learns_a_constant_disturbance(mirror_cls, sim) -> None:
    law = create('dob', loop=LOOP, shape=(3,))
    d = np.array([1.5, -0.7, 6.0])
    n = 6000
    run = sim(law.step, mirror_cls(LOOP.model, DT, (3,)), n, d=np.broadcast_to(d, (n, 3)))
    np.testing.assert_allclose(law.disturbance_estimate, d, rtol=1e-9)
    np.testing.assert_allclose(law.handover().integ, 0.0, atol=1e-9)
    assert np.abs(run.y[-100:]).max() < 1e-12


def test_q_filter_shapes() -> None:
    for q_type in ('binomial', 'butterworth'):
        for order in (2, 3, 5):
            cfg = DobConfig(q_cutoff_hz=200.0, q_order=order, q_type=q_type)
            num, den = q_filter(cfg)
            assert len(den) == order + 1
            assert len(num) == 1
            w = 2 * np.pi * np.array([0.0, 200.0])
            _, h = signal.freqs(num, den, worN=w)
            assert abs(h[0]) == pytest.approx(1.0)
            expected = 2 ** (-order / 2) if q_type == 'binomial' else math.sqrt(0.5)
            assert abs(h[1]) == pytest.approx(expected)


def independent_observer(
    y: np.ndarray, u: np.ndarray, v: np.ndarray, config: DobConfig
) -> np.ndarray:
    """dhat = Q Gpn^-1 y - Q v_applied from scratch (Tustin prewarped at the Q cutoff).

    v_applied = u + alpha v, delayed by L + 1/2 samples: the mean of samples k-L and k-L-1.
    The observer starts at rest at the first measurement: both filters at their steady state,
    the applied input before the start equal to the value that makes dhat = 0.
    """
    m, alpha = LOOP.model, LOOP.feedback.alpha
    k = m.num[0] * m.unit_rad
    wq = 2 * np.pi * config.q_cutoff_hz
    q_num, q_den = [wq**2], [1.0, 2 * wq, wq**2]  # (wq / (s + wq))^2
    inv_num = np.polymul(q_num, [1.0, m.den[1] + k * alpha, m.den[2]]) / k
    fs = wq / (2 * math.tan(wq * DT / 2))  # prewarped
    b1, a1 = signal.bilinear(inv_num, q_den, fs=fs)
    b2, a2 = signal.bilinear(q_num, q_den, fs=fs)
    applied = u + alpha * v
    lat = config.latency_samples
    w0 = y[0] * np.sum(b1) / np.sum(a1)  # the F1 steady-state output for y0: dhat = 0
    pad = np.concatenate([np.full(lat + 1, w0), applied])  # pad[j + lat + 1] = applied_j
    n = len(y)
    delayed = pad[:n] if lat == 0 else 0.5 * (pad[1 : n + 1] + pad[:n])
    o1, _ = signal.lfilter(b1, a1, y, zi=signal.lfilter_zi(b1, a1) * y[0])
    o2, _ = signal.lfilter(b2, a2, delayed, zi=signal.lfilter_zi(b2, a2) * w0)
    return o1 - o2


def test_observer_matches_an_independent_implementation(mirror_cls, sim) -> None:
    law = create('dob', loop=LOOP, shape=(1,))
    n = 2000
    k = np.arange(n)
    d = (0.8 * np.sin(2 * np.pi * 37 * k * DT) + 0.3)[:, None]
    noise = 1e-6 * np.random.default_rng(5).standard_normal((n, 1))
    dhat = []
    vel = []

    def step(y: np.ndarray, r: np.ndarray) -> np.ndarray:
        u = law.step(y, r)
        dhat.append(law.disturbance_estimate[0])
        vel.append(law.velocity_estimate[0])
        return u

    run = sim(step, mirror_cls(LOOP.model, DT, (1,)), n, d=d, noise=noise)
    expected = independent_observer(run.y[:, 0], run.u[:, 0], np.array(vel), DobConfig())
    np.testing.assert_allclose(dhat, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_switch_into_dob_warms_the_observer_up_on_the_history(mirror_cls, sim) -> None:
    # A DOB that takes over from a PID starts with the estimate an observer running in the
    # shadow of the PID would have: the history (y, u, v of the last samples) is replayed
    # through its filters. Here the run is shorter than the history, so the replay covers it
    # all and must equal the independent observer over the whole run, before and after.
    ctl = ModeSwitcher(config=ControllerConfig(mode='pid'), shape=(1,))
    n, k_switch = 700, 200
    k = np.arange(n)
    d = (1.0 * np.sin(2 * np.pi * 60 * k * DT))[:, None]  # the mirror moves by ~1 mrad
    dhat = np.full(n, np.nan)
    vel = np.empty(n)

    def before(j: int) -> None:
        if j == k_switch:
            ctl.switch('dob')
            dhat[j - 1] = ctl.law.disturbance_estimate[0]  # the warmed-up estimate

    def step(y: np.ndarray, r: np.ndarray) -> np.ndarray:
        u = ctl.step(y, r)
        vel[len(vel_seen)] = ctl.law.velocity_estimate[0]
        if ctl.mode == 'dob':
            dhat[len(vel_seen)] = ctl.law.disturbance_estimate[0]
        vel_seen.append(1)
        return u

    vel_seen: list[int] = []
    run = sim(step, mirror_cls(LOOP.model, DT, (1,)), n, d=d, before_step=before)
    expected = independent_observer(run.y[:, 0], run.u[:, 0], vel, DobConfig())
    after = slice(k_switch - 1, n)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(dhat[after], expected[after], rtol=1e-9, atol=1e-9 * scale)
    # The integrator's share of the compensation moved to the observer without a jump: the
    # change at the switch is below the PID's own changes just before (it was 2.6 times
    # larger when the observer started from a DC steady state instead of the history).
    du = np.abs(np.diff(run.u[:, 0]))
    assert du[k_switch - 1] < du[k_switch - 50 : k_switch - 1].max()
