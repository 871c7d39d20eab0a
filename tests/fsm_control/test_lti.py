"""Exact linearization of the laws, discrete state-space models and classical margins."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from fsm_control import DiscreteSS, LoopConfig, VelocityConfig, create, linearize, modes
from fsm_control.errors import ControlError
from fsm_control.laws.arc import ArcConfig
from fsm_control.laws.dob import DobConfig
from fsm_control.lti import margins

BASE = LoopConfig()


def _pid(**kw: object) -> LoopConfig:
    return dataclasses.replace(BASE, pid=dataclasses.replace(BASE.pid, **kw))


LOOPS = {
    'default': BASE,
    'd_on_velocity': _pid(d_source='velocity'),
    'no_antiwindup': _pid(antiwindup='none'),
    'conditional': _pid(antiwindup='conditional_integration'),
    'pd_only': _pid(i=0.0),
    'measured_velocity': dataclasses.replace(BASE, velocity=VelocityConfig(source='measured')),
}
SECTIONS = {
    'pid': [None],
    'dob': [
        None,
        DobConfig(latency_samples=0),
        DobConfig(q_order=3, q_type='butterworth', q_cutoff_hz=300.0, latency_samples=3),
    ],
    'arc': [None, ArcConfig(model='raw'), ArcConfig(k=2.0, gamma=400.0, d_min=-6.0, d_max=8.0)],
}
CASES = [
    pytest.param(loop, mode, cfg, id=f'{name}-{mode}-{i}')
    for name, loop in LOOPS.items()
    for mode, cfgs in SECTIONS.items()
    for i, cfg in enumerate(cfgs)
]


def test_cases_cover_the_control_laws() -> None:
    # Every mode whose command is a function of the loop (a system-identification mode that
    # injects a known signal is linear too, but its excitation is an input of its own).
    assert set(SECTIONS) <= set(modes())
    assert {'pid', 'dob', 'arc'} == set(SECTIONS)


@pytest.mark.parametrize(('loop', 'mode', 'config'), CASES)
def test_linear_model_reproduces_step(loop, mode, config) -> None:
    """Random small inputs: step() and the linear model agree to rounding, element by element."""
    shape = (2, 3)
    law = create(mode, loop=loop, config=config, shape=shape)
    ss = linearize(law)
    measured_velocity = loop.velocity.source == 'measured'
    assert ss.inputs == (('y', 'r', 'v') if measured_velocity else ('y', 'r'))
    rng = np.random.default_rng(11)
    n = 400
    w = np.zeros((n, len(ss.inputs), *shape))
    w[1:, 0] = 1e-6 * rng.standard_normal((n - 1, *shape))  # y
    w[1:, 1] = 1e-6 * np.cumsum(rng.standard_normal((n - 1, *shape)), axis=0) / 10  # r
    if measured_velocity:
        w[1:, 2] = 1e-3 * rng.standard_normal((n - 1, *shape))
    # w[0] = 0: the law starts at rest, as the linear model does (zero state).
    u = np.empty((n, *shape))
    dhat_max = 0.0
    for k in range(n):
        kwargs = {'velocity': w[k, 2]} if measured_velocity else {}
        u[k] = law.step(w[k, 0], w[k, 1], **kwargs)
        dhat_max = max(dhat_max, float(np.abs(law.disturbance_estimate).max()))
    # The linear region: no saturation, no clamp, no projection.
    assert law.stats.saturated_samples == 0
    assert np.abs(law.handover().integ).max() < loop.pid.i_clamp
    assert dhat_max < 5.0
    scale = np.abs(u).max()
    assert scale > 1e-4
    for idx in np.ndindex(*shape):
        lin = ss.simulate(w[(slice(None), slice(None), *idx)])[:, 0]
        assert np.abs(lin - u[(slice(None), *idx)]).max() <= 1e-12 * scale


def test_linearize_does_not_touch_the_law() -> None:
    law = create('arc', loop=BASE)
    for _ in range(5):
        law.step([1e-5, -1e-5])
    before = law.handover()
    linearize(law)
    after = law.handover()
    for f in ('y_prev', 'e_prev', 'v', 'integ', 'u', 'c', 'disturbance'):
        np.testing.assert_array_equal(getattr(before, f), getattr(after, f))


def test_pd_loop_has_no_integrator_pole() -> None:
    ss = linearize(create('pid', loop=_pid(i=0.0), shape=(1,)))
    assert np.all(np.abs(ss.poles() - 1.0) > 1e-6)
    ss_pid = linearize(create('pid', loop=BASE, shape=(1,)))
    assert np.any(np.abs(ss_pid.poles() - 1.0) < 1e-12)


# -- DiscreteSS ------------------------------------------------------------------------------


def _random_ss(seed: int) -> DiscreteSS:
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((4, 4))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    return DiscreteSS(
        A=a,
        B=rng.standard_normal((4, 2)),
        C=rng.standard_normal((3, 4)),
        D=rng.standard_normal((3, 2)),
        dt=1e-3,
        inputs=('a', 'b'),
        outputs=('x', 'y', 'z'),
    )


def test_freqresp_and_simulate_match_scipy() -> None:
    ss = _random_ss(1)
    f = np.array([0.0, 1.0, 37.0, 250.0, 499.0])
    h = ss.freqresp(f)
    w = 2 * np.pi * f * ss.dt
    for j in range(2):
        num, den = signal.ss2tf(ss.A, ss.B, ss.C, ss.D, input=j)
        for i in range(3):
            _, hij = signal.freqz(num[i], den, worN=w)
            np.testing.assert_allclose(h[:, i, j], hij, rtol=1e-9)
    u = np.random.default_rng(2).standard_normal((50, 2))
    _, y_ref, _ = signal.dlsim((ss.A, ss.B, ss.C, ss.D, ss.dt), u)
    np.testing.assert_allclose(ss.simulate(u), y_ref, rtol=1e-12, atol=1e-12)
    assert ss.is_stable()
    assert ss.index('y', output=True) == 1
    with pytest.raises(ControlError, match="no input 'q'"):
        ss.index('q', output=False)


def test_inconsistent_shapes_are_rejected() -> None:
    with pytest.raises(ControlError, match='inconsistent'):
        DiscreteSS(A=np.eye(2), B=np.ones((3, 1)), C=np.ones((1, 2)), D=np.zeros((1, 1)), dt=1.0)
    with pytest.raises(ControlError, match='D has shape'):
        DiscreteSS(A=np.eye(2), B=np.ones((2, 1)), C=np.ones((1, 2)), D=np.zeros((2, 1)), dt=1.0)


# -- margins of an analytic loop -------------------------------------------------------------


def test_margins_of_an_integrator_with_delay() -> None:
    """L = (wc / jw) exp(-j w tau): crossover at wc, PM = 90 - wc tau, GM = pi / (2 tau wc)."""
    dt = 2e-4
    wc, tau = 2 * np.pi * 80.0, 1e-3

    def loop_gain(f: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * np.asarray(f)
        return np.asarray(wc / (1j * w) * np.exp(-1j * w * tau), dtype=complex)

    m = margins(loop_gain, dt)
    assert m.f_gain_crossover_hz == pytest.approx(80.0, rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(wc * tau), rel=1e-9)
    w180 = math.pi / (2 * tau)
    assert m.f_phase_crossover_hz == pytest.approx(w180 / (2 * np.pi), rel=1e-9)
    assert m.gain_margin == pytest.approx(w180 / wc, rel=1e-9)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(w180 / wc))
    # Ms: the largest 1 / |1 + L| (the grid's maximum, so within its resolution).
    f = np.geomspace(0.01, 2499.0, 200_000)
    assert m.ms == pytest.approx(float(np.max(1 / np.abs(1 + loop_gain(f)))), rel=1e-5)


def test_margins_pick_the_smallest() -> None:
    # A delay with a falling gain crosses -180 deg at 250, 750, ... 2250 Hz with GM 3.25,
    # 5.75, ...: the smallest is reported. Then a response that is real negative at Nyquist.
    dt = 2e-4
    tau = 2e-3

    def delay(f: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * np.asarray(f)
        return np.asarray(0.5 / (1 + w / (2 * np.pi * 400)) * np.exp(-1j * w * tau), complex)

    m = margins(delay, dt)
    assert m.f_phase_crossover_hz == pytest.approx(250.0, rel=1e-9)
    assert m.gain_margin == pytest.approx(2.0 * (1 + 250 / 400), rel=1e-9)
    assert math.isinf(m.phase_margin_deg)  # |L| < 1 everywhere
    assert math.isnan(m.f_gain_crossover_hz)

    def at_nyquist(f: np.ndarray) -> np.ndarray:
        z = np.exp(2j * np.pi * np.asarray(f) * dt)
        return np.asarray(-0.25 * (1 - 1 / z) / 2, dtype=complex)  # L(z=-1) = -0.25

    m = margins(at_nyquist, dt)
    assert m.gain_margin == pytest.approx(4.0)
    assert m.f_phase_crossover_hz == pytest.approx(2500.0)
