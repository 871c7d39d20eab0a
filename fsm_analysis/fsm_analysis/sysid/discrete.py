"""The exact discrete model of an identified plant: zero-order hold, known latency and delay.

The same period model the plant simulator runs (`fsm_plant_sim.linear_plant`), so a fit of
this response is a fit of what the simulator (or a real mirror sampled the same way) does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from fsm_analysis.sysid.data import ComplexArray, FloatArray, IdentifiedModel
from fsm_plant_sim import PlantConfig
from fsm_plant_sim.config import SensorConfig
from fsm_plant_sim.model import linear_plant


def _plant_config(model: IdentifiedModel, latency: int) -> PlantConfig:
    meas = min(1, int(latency))
    return PlantConfig(
        model=model.transfer_model(),
        sensor=SensorConfig(noise_rms=0.0, latency_samples=meas),
        command_latency_samples=int(latency) - meas,
        substeps=1,
    )


def _expm1_over(p: ComplexArray, t: float) -> ComplexArray:
    """(e^{p t} - 1) / p, t where p = 0."""
    small = np.abs(p) * t < 1e-9
    safe = np.where(small, 1.0, p)
    out: ComplexArray = np.where(small, t + 0.5 * p * t * t, np.expm1(p * t) / safe)
    return out


@dataclass(frozen=True, kw_only=True)
class _Modal:
    """Exact period model in modal form: y = z^-shift sum_i (g0_i z^-1 + g1_i z^-2)/(1 - a_i z^-1)."""

    a: ComplexArray
    g0: ComplexArray
    g1: ComplexArray
    shift: int


def _modal(model: IdentifiedModel, dt: float, latency: int) -> _Modal | None:
    """Modal form of the ZOH period model (None when the poles are repeated).

    G(s) = sum r_i / (s - p_i) (strictly proper, distinct poles), delay = (m + phi) dt: over a
    period the input of m samples ago acts during the last (1 - phi) dt, the one before during
    the first phi dt -- the modified z-transform, what `fsm_plant_sim.linear_plant` builds with
    matrix exponentials (the consistency is tested), here without any matrix function.
    """
    den = np.asarray(model.den, dtype=float)
    num = np.asarray(model.num, dtype=float) * model.unit_rad
    p = np.roots(den).astype(complex)
    n = len(p)
    if n == 0:
        return None
    scale = max(float(np.max(np.abs(p))), 1.0)
    if n > 1:
        gaps = np.abs(p[:, None] - p[None, :]) + np.eye(n) * scale
        if float(gaps.min()) < 1e-7 * scale:
            return None
    r = np.polyval(num, p) / np.polyval(np.polyder(den), p)
    delay = model.delay_s
    m_whole = math.floor(delay / dt + 1e-12)
    frac = delay - m_whole * dt
    if frac < 1e-12 * dt:
        frac = 0.0
    late = dt - frac
    a = np.exp(p * dt)
    g0 = r * _expm1_over(p, late)
    g1 = np.exp(p * late) * r * _expm1_over(p, frac) if frac > 0 else np.zeros_like(p)
    return _Modal(a=a, g0=g0, g1=g1, shift=int(latency) + m_whole)


def discrete_transfer(
    model: IdentifiedModel, dt: float, latency: int
) -> tuple[FloatArray, FloatArray]:
    """(b, a) in powers of z^-1 of u_k -> y_k: zero-order hold, delay, `latency` samples.

    The plant simulator's exact period model (`fsm_plant_sim.linear_plant`) of this model.
    """
    md = _modal(model, dt, latency)
    if md is None:
        lp = linear_plant(_plant_config(model, latency), dt)
        b, a = signal.ss2tf(lp.A, lp.B[:, :1], lp.C[:1], np.zeros((1, 1)))
        return np.asarray(b[0], dtype=float), np.asarray(a, dtype=float)
    den = np.poly(md.a)  # prod (1 - a_i z^-1), coefficients of z^0, z^-1, ...
    n = len(md.a)
    num = np.zeros(n + 2, dtype=complex)
    for i in range(n):
        rest = np.poly(np.delete(md.a, i)) if n > 1 else np.ones(1, dtype=complex)
        term = np.convolve([0.0, md.g0[i], md.g1[i]], rest)
        num[: len(term)] += term
    b = np.concatenate([np.zeros(md.shift), num.real])
    return np.asarray(b, dtype=float), np.asarray(den.real, dtype=float)


def discrete_response(
    model: IdentifiedModel, f_hz: FloatArray, dt: float, latency: int
) -> ComplexArray:
    """Exact discrete response u -> y [rad/V] of `model` at `f_hz`."""
    zi = np.exp(-2j * math.pi * np.asarray(f_hz, dtype=float) * dt)  # z^-1
    md = _modal(model, dt, latency)
    if md is None:
        b, a = discrete_transfer(model, dt, latency)
        h = np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)
        return np.asarray(h, dtype=complex)
    terms = (md.g0[None, :] * zi[:, None] + md.g1[None, :] * zi[:, None] ** 2) / (
        1.0 - md.a[None, :] * zi[:, None]
    )
    out: ComplexArray = terms.sum(axis=1) * zi**md.shift
    return out


def simulate_output(
    model: IdentifiedModel, command: FloatArray, dt: float, latency: int
) -> FloatArray:
    """Angle [rad] the model gives for the command [V] (each axis from rest, means removed)."""
    b, a = discrete_transfer(model, dt, latency)
    u = np.asarray(command, dtype=float)
    out: FloatArray = signal.lfilter(b, a, u - u.mean(axis=0), axis=0)
    return out


def step_response(
    model: IdentifiedModel, dt: float, latency: int, duration_s: float = 0.25
) -> tuple[FloatArray, FloatArray]:
    """(t [s], angle [model unit]) for a 1 V step of the command."""
    n = max(2, round(duration_s / dt))
    b, a = discrete_transfer(model, dt, latency)
    y = np.asarray(signal.lfilter(b, a, np.ones(n)), dtype=float) / model.unit_rad
    t: FloatArray = np.arange(n, dtype=float) * dt
    return t, y
