"""The accelerometer feedforward: the designed filter, the learning filter, their guards."""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from fsm_control import ControllerConfig, ModeSwitcher
from fsm_control.errors import ConfigError
from fsm_control.feedforward import (
    ACCEL_LIMIT,
    AdaptiveFeedforward,
    Feedforward,
    FeedforwardConfig,
    FixedFeedforward,
    design_lead,
    predictor_coefficients,
    secondary_path,
)

DT = 2e-4
CTL = ControllerConfig()
LOOP = CTL.loop


def _impulse_response(ff: Feedforward, n: int) -> np.ndarray:
    """u_ff for a unit impulse on the x axis (the tilt axis stays 0)."""
    out = np.empty(n)
    for k in range(n):
        x = np.array([1.0 if k == 0 else 0.0, 0.0])
        out[k] = ff.step(x, np.zeros(2))[0]
        ff.after_command(np.zeros(2), False)
    return out


def _prewarped(num: list[float], den: list[float], f_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """python-control's Tustin with prewarping at f_hz (an independent discretization)."""
    sys_d = control.sample_system(
        control.tf(num, den), DT, method='tustin', prewarp_frequency=2 * math.pi * f_hz
    )
    return np.asarray(sys_d.num[0][0], float), np.asarray(sys_d.den[0][0], float)


@pytest.mark.parametrize('path_hz', [0.0, 35.0])
def test_fixed_filter_matches_an_independent_frequency_domain_design(path_hz: float) -> None:
    cfg = FixedFeedforward(
        gain=(0.0023, 0.002), path_hz=path_hz, path_zeta=0.3, rolloff_hz=1000.0, lead_samples=3.7
    )
    ff = Feedforward(config=FeedforwardConfig(mode='fixed', fade_s=0.0, fixed=cfg), loop=LOOP)
    h = _impulse_response(ff, 20000)
    f = np.array([1.0, 5.0, 22.0, 44.0, 100.0, 300.0, 1000.0, 2000.0])
    z = np.exp(2j * np.pi * f * DT)
    got = np.array([np.sum(h * zi ** -np.arange(len(h))) for zi in z])
    # the same design, built from its definition with python-control and scipy
    wr = 2 * math.pi * 1000.0
    b, a = _prewarped([wr], [1.0, wr], 1000.0)
    resp = signal.freqz(b, a, worN=f, fs=1 / DT)[1]
    if path_hz:
        w = 2 * math.pi * path_hz
        bp, ap = _prewarped([w * w], [1.0, 2 * 0.3 * w, w * w], path_hz)
        resp = resp * signal.freqz(bp, ap, worN=f, fs=1 / DT)[1]
    c = predictor_coefficients(3.7)
    resp = resp * (c[0] + c[1] / z + c[2] / z**2)
    want = -0.0023 * resp
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_the_predictor_leads_by_its_samples_at_low_frequency() -> None:
    # x_{k+L} of a slow sine, to the third-order error bound L (L + 1) (L + 2) / 6 (w dt)^3
    for lead in (0.5, 2.9, 3.7):
        c = np.array(predictor_coefficients(lead))
        w = 2 * math.pi * 22.0 * DT
        k = np.arange(3)
        x = np.sin(w * (100 - k))
        bound = lead * (lead + 1) * (lead + 2) / 6 * w**3
        assert abs(c @ x - math.sin(w * (100 + lead))) <= 1.01 * bound
    # the linear extrapolation errs by the 2.6 % the docstring gives at 44 Hz, this one does not
    w = 2 * math.pi * 44.0 * DT
    lin = abs(4.7 - 3.7 * np.exp(-1j * w))
    quad = abs(sum(ci * np.exp(-1j * w * i) for i, ci in enumerate(predictor_coefficients(3.7))))
    assert abs(lin - 1) > 0.02
    assert abs(quad - 1) < 0.005


def test_design_lead_adds_the_known_delays() -> None:
    p = math.exp(-2 * math.pi * 1000.0 * DT)
    lead = design_lead(
        dt=DT,
        accel_latency_samples=1,
        accel_bandwidth_hz=1000.0,
        command_latency_samples=1,
        rolloff_hz=1000.0,
        within_period=True,
    )
    assert lead == pytest.approx(2 + p / (1 - p) + 1 / (2 * math.pi * 1000.0 * DT) + 0.5)


def _open_loop(
    ff: Feedforward, x: np.ndarray, d_of_x, noise: float, loop=LOOP, seed: int = 0
) -> np.ndarray:
    """y = G_L (d + u_ff) + noise, G_L the secondary path exactly; returns the error y."""
    g = secondary_path(loop, 2)
    rng = np.random.default_rng(seed)
    s = np.zeros((2, g.n_states))
    out = np.empty((len(x), 2))
    d = d_of_x(x)
    for k in range(len(x)):
        y = s @ g.C[0] + noise * rng.standard_normal(2)
        u = ff.step(x[k], y)
        ff.after_command(u, False)
        s = s @ g.A.T + (d[k] + u)[:, None] * g.B[:, 0]
        out[k] = y
    return out


def test_adaptive_weights_converge_to_the_wiener_solution_of_a_known_path() -> None:
    # A known FIR path from the reading to the disturbance, a coloured reading, sensor noise;
    # a secondary path with a wide band (a first-order mirror at 1 kHz) so that every tap
    # shows in the error and the Wiener solution is well determined.
    w0 = 2 * math.pi * 1000.0
    loop = CTL.with_updates({'model.num': (w0 * w0,), 'model.den': (1.0, 1.4 * w0, w0 * w0)}).loop
    rng = np.random.default_rng(1)
    n = 30000
    x = signal.lfilter([1.0], [1.0, -0.5], rng.standard_normal((n, 2)), axis=0)
    path = np.array([0.004, -0.0025, 0.001, 0.0005])
    cfg = AdaptiveFeedforward(taps=4, step=0.5, step_final=0.05, step_time_s=0.5, lead_samples=0.0)
    ff = Feedforward(config=FeedforwardConfig(mode='adaptive', fade_s=0.0, adaptive=cfg), loop=loop)
    err = _open_loop(ff, x, lambda x: signal.lfilter(path, [1.0], x, axis=0), noise=1e-8, loop=loop)
    w = ff.weights
    assert w is not None
    # The Wiener solution, computed independently: least squares of the filtered regressors
    # (scipy's lfilter through python-control's discretization of the same plant + latency).
    g = secondary_path(loop, 2)
    num, den = signal.ss2tf(g.A, g.B, g.C, g.D)
    for axis in range(2):
        xf = signal.lfilter(num[0], den, x[:, axis])
        r = signal.lfilter(num[0], den, signal.lfilter(path, [1.0], x[:, axis]))
        X = np.stack([np.concatenate([np.zeros(j), xf[: n - j]]) for j in range(4)], axis=1)
        wiener, *_ = np.linalg.lstsq(X[1000:], -r[1000:], rcond=None)
        np.testing.assert_allclose(wiener, -path, rtol=1e-3)  # the known path, noise aside
        np.testing.assert_allclose(w[:, axis, axis], wiener, rtol=0.05)
    assert np.sqrt(np.mean(err[-5000:] ** 2)) < 1.2e-8  # the sensor noise is what is left


def test_adaptive_filter_cancels_a_gain_with_latency() -> None:
    # what the suite's vibration needs: a gain met 2.9 samples ahead, from zero weights, on a
    # smooth (predictable) reading: 4th-order low-pass noise below 30 Hz
    rng = np.random.default_rng(2)
    n = 20000
    b, a = signal.butter(4, 30.0, fs=1 / DT)
    x = 20.0 * signal.lfilter(b, a, rng.standard_normal((n, 2)), axis=0)  # m/s^2, as a mount's
    k = 0.0023

    def d_of_x(x: np.ndarray) -> np.ndarray:
        t = np.arange(len(x))
        return np.stack([k * np.interp(t + 2.9, t, x[:, a]) for a in range(2)], axis=1)

    ff = Feedforward(config=FeedforwardConfig(mode='adaptive'), loop=LOOP)
    err = _open_loop(ff, x, d_of_x, noise=0.0)
    ff_off = Feedforward(config=FeedforwardConfig(mode='none'), loop=LOOP)
    base = _open_loop(ff_off, x, d_of_x, noise=0.0)
    tail = slice(n // 2, None)
    assert np.sqrt(np.mean(err[tail] ** 2)) < 0.02 * np.sqrt(np.mean(base[tail] ** 2))


@settings(max_examples=40, deadline=None)
@given(
    scale=st.floats(1e-3, 1e3),
    step=st.floats(0.01, 1.99),
    bound=st.floats(1e-4, 1.0),
    seed=st.integers(0, 2**16),
)
def test_projection_keeps_the_weights_bounded(
    scale: float, step: float, bound: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    cfg = AdaptiveFeedforward(step=step, step_final=step, bound=bound, regularization=1e-12)
    ff = Feedforward(config=FeedforwardConfig(mode='adaptive', fade_s=0.0, adaptive=cfg), loop=LOOP)
    c_sum = sum(abs(c) for c in predictor_coefficients(cfg.lead_samples))
    for _ in range(300):
        x = np.clip(scale * rng.standard_normal(2), -ACCEL_LIMIT, ACCEL_LIMIT)
        y = scale * 1e-2 * rng.standard_normal(2)  # errors the filter cannot explain
        u = ff.step(x, y)
        ff.after_command(u, False)
        w = ff.weights
        assert w is not None
        assert np.all(np.abs(w) <= bound)
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= bound * cfg.taps * c_sum * ACCEL_LIMIT + 1e-12)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, 2 * ACCEL_LIMIT])
@pytest.mark.parametrize('mode', ['fixed', 'adaptive'])
def test_bad_accelerometer_input_never_reaches_the_command(bad: float, mode: str) -> None:
    ctl = CTL.with_updates(
        {'mode': 'arc', 'feedforward.mode': mode, 'feedforward.fixed.gain': [0.01, 0.01]}
    )
    sw = ModeSwitcher(config=ctl, shape=(2,))
    rng = np.random.default_rng(3)
    lim = ctl.loop.command_limit
    for k in range(2000):
        y = 1e-5 * rng.standard_normal(2)
        accel = 5.0 * rng.standard_normal(2)
        if 1000 <= k < 1500:
            accel[k % 2] = bad  # one axis broken: the whole reading is rejected
        u = sw.step(y, None, accel=accel)
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= lim)
    ff = sw.feedforward
    assert ff.dropouts == 500
    # during the drop-out the feedforward faded out completely and the feedback went on
    sw2 = ModeSwitcher(config=ctl, shape=(2,))
    for _ in range(1000):
        sw2.step(np.zeros(2), None, accel=np.full(2, bad))
    assert sw2.feedforward.level == 0.0
    assert np.all(sw2.feedforward.output == 0.0)


def test_a_missing_reading_freezes_the_adaptation() -> None:
    ctl = CTL.with_updates({'feedforward.mode': 'adaptive'})
    sw = ModeSwitcher(config=ctl, shape=(2,))
    rng = np.random.default_rng(4)
    for _ in range(500):
        sw.step(1e-5 * rng.standard_normal(2), None, accel=rng.standard_normal(2))
    w = sw.feedforward.weights.copy()
    for _ in range(200):
        sw.step(1e-5 * rng.standard_normal(2), None, accel=None)
    np.testing.assert_array_equal(sw.feedforward.weights, w)


def test_weights_survive_a_watchdog_reset_and_fade_back_in() -> None:
    ctl = CTL.with_updates({'feedforward.mode': 'adaptive'})
    sw = ModeSwitcher(config=ctl, shape=(2,))
    rng = np.random.default_rng(5)
    for _ in range(500):
        sw.step(1e-5 * rng.standard_normal(2), None, accel=rng.standard_normal(2))
    w = sw.feedforward.weights.copy()
    sw.reset()
    assert sw.feedforward.level == 0.0
    np.testing.assert_array_equal(sw.feedforward.weights, w)


def _jumps(u: np.ndarray) -> np.ndarray:
    return np.max(np.abs(np.diff(u, axis=0)), axis=-1)


@pytest.mark.parametrize('law', ['pid', 'arc'])
def test_switching_the_feedforward_on_and_off_is_bumpless(law: str) -> None:
    from fsm_analysis.engine import base_motion, simulate
    from fsm_analysis.scenario import load_scenario

    sc = load_scenario('paper-vibration')
    n = 6000
    on, off, other = 1000, 4000, 2500
    motion = base_motion(sc.vibration, dt=sc.dt, n_steps=n, seeds=(0,))
    ctl = sc.controller.with_updates({'mode': law})
    tr = simulate(
        controller=ctl,
        plant=sc.plant,
        n_steps=n,
        seeds=(0,),
        base=motion,
        schedule=[
            (on, {'feedforward.mode': 'adaptive'}),
            (other, 'dob'),  # a mode switch under feedforward keeps it (and its weights)
            (off, {'feedforward.mode': 'none'}),
        ],
    )
    j = _jumps(tr.command[:, 0, :])
    typical = np.percentile(j, 99)
    fade = round(ctl.feedforward.fade_s / sc.dt)
    for k in (on, other, off):
        assert np.max(j[k - 1 : k + fade]) <= 1.5 * typical, k
    uff = tr.feedforward[:, 0, :]
    assert np.all(uff[:on] == 0)
    assert np.all(uff[off + fade + 1 :] == 0)
    assert np.sqrt(np.mean(uff[other - 200 : other + 200] ** 2)) > 1e-3  # on through the switch


def test_invalid_feedforward_parameters_are_rejected_with_a_reason() -> None:
    for key, value, reason in (
        ('feedforward.mode', 'bogus', 'feedforward.mode'),
        ('feedforward.adaptive.step', 2.5, 'step'),
        ('feedforward.adaptive.taps', 0, 'taps'),
        ('feedforward.adaptive.bound', 0.0, 'bound'),
        ('feedforward.fixed.gain', [0.1], 'gain'),
        ('feedforward.fixed.lead_samples', -1.0, 'lead_samples'),
        ('feedforward.fade_s', math.nan, 'fade_s'),
    ):
        with pytest.raises(ConfigError, match=reason):
            CTL.with_updates({key: value})


def test_the_feedforward_needs_two_axes_only_when_on() -> None:
    Feedforward(config=FeedforwardConfig(), loop=LOOP, shape=(1,))  # off: fine
    with pytest.raises(ConfigError, match='two axes'):
        Feedforward(config=FeedforwardConfig(mode='fixed'), loop=LOOP, shape=(1,))


def test_replace_keeps_validation() -> None:
    with pytest.raises(ConfigError):
        replace(AdaptiveFeedforward(), step_final=3.0)
