"""Nominal model (paper eq. 1) and the differential feedback compensation (eq. 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsm_control import (
    ConfigError,
    FeedbackConfig,
    LoopAnalysis,
    LoopConfig,
    NominalModel,
    PidConfig,
    VelocityConfig,
    alpha_for_damping,
    create,
)
from fsm_control.loop_analysis import nominal_plant
from fsm_control.nominal import DEFAULT_ALPHA, DEFAULT_TARGET_DAMPING

MODEL = NominalModel()


def test_paper_model() -> None:
    # 455000 / (s^2 + 32.5 s + 77000), V -> mrad: wn = 277.5 rad/s (44.2 Hz), zeta = 0.0586.
    assert MODEL.gain_rad == pytest.approx(455.0)
    assert MODEL.wn == pytest.approx(math.sqrt(77000.0))
    assert MODEL.wn / (2 * math.pi) == pytest.approx(44.16, abs=0.01)
    assert MODEL.zeta == pytest.approx(32.5 / (2 * math.sqrt(77000.0)))
    j, b, c = MODEL.jbc()
    # eq. 9: J th'' + B th' + C th = u  <=>  th/u = (1/J) / (s^2 + B/J s + C/J)
    assert (1 / j, b / j, c / j) == pytest.approx((455.0, 32.5, 77000.0))
    j2, b2, c2 = MODEL.jbc(0.3)
    assert (j2, c2) == (j, c)
    assert b2 == pytest.approx(b + 0.3)


@pytest.mark.parametrize('zeta', [0.1, 0.4, 0.7, 1.0, 1.6])
def test_alpha_gives_the_compensated_plant_exactly_the_target_damping(zeta) -> None:
    alpha = alpha_for_damping(MODEL, zeta)
    den = MODEL.compensated_den(alpha)
    poles = np.roots(den)
    # The poles of s^2 + 2 zeta wn s + wn^2: product wn^2, sum -2 zeta wn.
    assert np.prod(poles).real == pytest.approx(MODEL.wn**2, rel=1e-12)
    assert -np.sum(poles).real / (2 * MODEL.wn) == pytest.approx(zeta, rel=1e-12)
    if zeta < 1:
        p = poles[0]
        assert -p.real / abs(p) == pytest.approx(zeta, rel=1e-12)
        assert abs(p) == pytest.approx(MODEL.wn, rel=1e-12)
    # eq. (2) with k = gain: s^2 + (2 xi wn + alpha k) s + wn^2
    assert den[1] == pytest.approx(2 * MODEL.zeta * MODEL.wn + alpha * MODEL.gain_rad)


def test_default_alpha_is_the_paper_rule() -> None:
    assert DEFAULT_TARGET_DAMPING == 0.7
    assert alpha_for_damping(MODEL, 0.7) == DEFAULT_ALPHA
    assert LoopConfig().feedback.alpha == DEFAULT_ALPHA
    assert pytest.approx((2 * 0.7 * math.sqrt(77000) - 32.5) / 455.0) == DEFAULT_ALPHA


def test_alpha_for_damping_rejects_impossible_targets() -> None:
    with pytest.raises(ConfigError, match=r'below the mirror own damping 0\.0586'):
        alpha_for_damping(MODEL, 0.05)
    with pytest.raises(ConfigError, match='must be > 0'):
        alpha_for_damping(MODEL, 0.0)


def df_only_dominant_poles(dt: float, f_v: float, latency: int, zeta: float) -> np.ndarray:
    """Continuous-equivalent poles ln(z)/dt of the discrete loop with only u = -alpha v."""
    alpha = alpha_for_damping(MODEL, zeta)
    loop = LoopConfig(
        dt=dt,
        velocity=VelocityConfig(cutoff_hz=f_v),
        feedback=FeedbackConfig(alpha=alpha),
        pid=PidConfig(p=0.0, i=0.0, d=0.0, d_cutoff_hz=0.1 / dt),
    )
    plant = nominal_plant(MODEL, dt, measurement_latency=latency, command_latency=latency)
    an = LoopAnalysis.of(create('pid', loop=loop, shape=(1,)), plant)
    z = an.closed.poles()
    s = np.log(z[np.abs(z) > 1e-9].astype(complex)) / dt
    target = np.roots(MODEL.compensated_den(alpha))
    return np.array([s[np.argmin(np.abs(s - t))] for t in target]), target


@pytest.mark.parametrize('zeta', [0.4, 0.7])
def test_closed_differential_feedback_loop_has_the_target_poles(zeta) -> None:
    # The law's velocity estimate is a filtered backward difference: with a fast filter and no
    # latency, the discrete loop's dominant poles converge to eq. (2)'s at first order in dt.
    errors = []
    for dt in (2e-4, 2e-5, 2e-6):
        poles, target = df_only_dominant_poles(dt, 0.48 / dt, 0, zeta)
        errors.append(float(np.max(np.abs(poles - target)) / MODEL.wn))
    assert errors[1] < 0.01  # 50 kHz: within 1 %
    assert errors[2] < 0.001
    assert errors[0] / errors[1] == pytest.approx(10.0, rel=0.2)  # first order in dt
    assert errors[1] / errors[2] == pytest.approx(10.0, rel=0.2)
    poles, _ = df_only_dominant_poles(2e-6, 0.48 / 2e-6, 0, zeta)
    assert -poles[0].real / abs(poles[0]) == pytest.approx(zeta, rel=1e-3)


def test_differential_feedback_at_the_paper_rate() -> None:
    # At 5 kHz, with the default 1 kHz velocity filter and 1 + 1 samples of latency, the
    # velocity feedback acts late: the closed DF loop is damped 0.81 (not 0.7) and 19 %
    # faster. Recorded here, since the design rule of alpha is the continuous one (eq. 2).
    poles, _ = df_only_dominant_poles(2e-4, 1000.0, 1, 0.7)
    p = poles[0]
    assert -p.real / abs(p) == pytest.approx(0.81, abs=0.005)
    assert abs(p) / MODEL.wn == pytest.approx(1.19, abs=0.005)
