"""Fitting a continuous G(s) to a measured frequency response, and the step-response correction.

A linear Levy fit refined by Sanathanan-Koerner iterations, then nonlinear least squares on the
exact discrete response (`discrete`), then the time-domain refinement that does by optimization
what the paper did by hand (section 2.1).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from fsm_analysis.errors import SysIdError
from fsm_analysis.sysid.data import (
    MAX_DELAY_SAMPLES,
    MIN_FIT_POINTS,
    MODEL_UNIT_RAD,
    ComplexArray,
    FloatArray,
    FrequencyResponse,
    IdentifiedModel,
    ModelFit,
    SweepRecord,
)
from fsm_analysis.sysid.discrete import discrete_response, simulate_output
from fsm_plant_sim import PlantError


def _stabilize(den: FloatArray) -> FloatArray:
    """Reflect right-half-plane roots into the left half (keeps the magnitude response)."""
    roots = np.roots(den)
    if roots.size == 0:
        return den
    scale = max(float(np.max(np.abs(roots))), 1e-12)
    re = -np.maximum(np.abs(roots.real), 1e-6 * scale)
    fixed = re + 1j * roots.imag
    out: FloatArray = np.real(np.poly(fixed)) * den[0]
    return out


def levy_sk(
    f_hz: FloatArray,
    h: ComplexArray,
    weights: FloatArray,
    *,
    order: int,
    zeros: int,
    iterations: int = 15,
) -> tuple[FloatArray, FloatArray]:
    """Continuous (num, den) fitting h(f) by Levy + Sanathanan-Koerner iterations.

    Minimises sum w |b(s) - h a(s)|^2 / |a_prev(s)|^2 with a monic (linear least squares per
    iteration), in the normalised variable s / w0 for conditioning. Weights are relative:
    w / |h|^2 makes the error relative to the response.
    """
    w0 = 2.0 * math.pi * math.sqrt(float(f_hz.min()) * float(f_hz.max()))
    s = 2j * math.pi * f_hz / w0
    n, m = order, zeros
    wt = np.sqrt(weights) / np.maximum(np.abs(h), 1e-300)
    a_prev = np.ones_like(s)
    coef = np.zeros(m + 1 + n)
    for _ in range(iterations):
        sw = wt / np.abs(a_prev)
        cols = [s**k for k in range(m + 1)] + [-h * s**k for k in range(n)]
        mat = np.stack(cols, axis=1) * sw[:, None]
        rhs = h * s**n * sw
        big = np.vstack([mat.real, mat.imag])
        vec = np.concatenate([rhs.real, rhs.imag])
        norms = np.linalg.norm(big, axis=0)
        norms[norms == 0] = 1.0
        sol, *_ = np.linalg.lstsq(big / norms, vec, rcond=None)
        new = sol / norms
        a_poly = np.concatenate([[1.0], new[m + 1 :][::-1]])  # highest power first
        a_prev = np.polyval(a_poly, s)
        if np.allclose(new, coef, rtol=1e-10, atol=0.0):
            coef = new
            break
        coef = new
    b = coef[: m + 1]
    a = np.concatenate([coef[m + 1 :], [1.0]])  # lowest power first, a_n = 1
    # G(s) = sum b_k (s/w0)^k / sum a_k (s/w0)^k; multiply both by w0^n.
    num = np.array([b[k] * w0 ** (n - k) for k in range(m, -1, -1)])
    den = np.array([a[k] * w0 ** (n - k) for k in range(n, -1, -1)])
    den = _stabilize(den)
    return num / den[0], den / den[0]


class _Params:
    """Packing of a model into the optimiser's vector.

    Denominator coefficients (all positive for a stable polynomial) by their logarithms; a
    constant numerator by the logarithm of its magnitude (its sign fixed); a numerator with
    zeros linearly, scaled by its largest initial coefficient; the delay in samples.
    """

    def __init__(self, model: IdentifiedModel, *, fit_delay: bool, dt: float) -> None:
        self.n = model.order
        self.m = model.n_zeros
        self.dt = dt
        self.unit = model.unit_rad
        self.fit_delay = fit_delay
        self.delay = model.delay_s
        self.sign = 1.0 if model.num[0] >= 0 else -1.0
        self.scale = max(abs(v) for v in model.num) or 1.0

    def pack(self, model: IdentifiedModel) -> FloatArray:
        if self.m == 0:
            x_num = [math.log(max(abs(model.num[0]), 1e-300))]
        else:
            x_num = [v / self.scale for v in model.num]
        x_den = [math.log(max(v, 1e-300)) for v in model.den[1:]]
        x = [*x_num, *x_den]
        if self.fit_delay:
            x.append(min(max(model.delay_s / self.dt, 1e-3), MAX_DELAY_SAMPLES - 1e-3))
        return np.asarray(x, dtype=float)

    def unpack(self, x: FloatArray) -> IdentifiedModel:
        k = self.m + 1
        if self.m == 0:
            num: tuple[float, ...] = (self.sign * math.exp(float(x[0])),)
        else:
            num = tuple(float(v) * self.scale for v in x[:k])
        den = (1.0, *(math.exp(float(v)) for v in x[k : k + self.n]))
        delay = float(x[k + self.n]) * self.dt if self.fit_delay else self.delay
        return IdentifiedModel(num=num, den=den, delay_s=delay, unit_rad=self.unit)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        size = self.m + 1 + self.n + (1 if self.fit_delay else 0)
        lo = np.full(size, -np.inf)
        hi = np.full(size, np.inf)
        if self.fit_delay:
            lo[-1], hi[-1] = 0.0, MAX_DELAY_SAMPLES
        return lo, hi


def _safe(fun: Callable[[FloatArray], FloatArray], size: int) -> Callable[[FloatArray], FloatArray]:
    """A residual function that answers a huge residual where the model cannot be built."""

    def wrapped(x: FloatArray) -> FloatArray:
        try:
            r = fun(x)
        except (PlantError, SysIdError, linalg.LinAlgError, ValueError, OverflowError):
            return np.full(size, 1e6)
        if not np.all(np.isfinite(r)):
            return np.full(size, 1e6)
        return r

    return wrapped


def frequency_error(
    model: IdentifiedModel,
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    dt: float,
    latency: int,
) -> float:
    """Coherence-weighted RMS relative error of the complex response over the fit band [%]."""
    f = frf.f_hz[mask]
    h = frf.response[mask] / model.unit_rad
    hm = discrete_response(model, f, dt, latency) / model.unit_rad
    w = weights[mask]
    e = np.abs(hm - h) ** 2 / np.abs(h) ** 2
    return 100.0 * math.sqrt(float(np.sum(w * e) / np.sum(w)))


def _peak_start(f: FloatArray, hc: ComplexArray) -> tuple[FloatArray, FloatArray] | None:
    """Second-order start by peak picking: resonance, half-power bandwidth, gain."""
    mag = np.abs(hc)
    i = int(np.argmax(mag))
    fp = float(f[i])
    if fp <= 0:
        return None
    half = mag[i] / math.sqrt(2.0)
    lo = np.flatnonzero((f < fp) & (mag <= half))
    hi = np.flatnonzero((f > fp) & (mag <= half))
    if lo.size and hi.size:
        zeta = min(max((float(f[hi[0]]) - float(f[lo[-1]])) / (2.0 * fp), 1e-3), 1.0)
    else:
        zeta = 0.5
    wn = 2.0 * math.pi * fp
    sign = 1.0 if float(np.real(hc[0])) >= 0 else -1.0
    # Gain from the low-frequency plateau if there is one, else from the peak k/(2 zeta wn^2).
    low = f[0] < fp / 3.0
    k = float(mag[0]) * wn * wn if low else float(mag[i]) * 2.0 * zeta * wn * wn
    return np.array([sign * k]), np.array([1.0, 2.0 * zeta * wn, wn * wn])


def _starts(
    f: FloatArray,
    hc: ComplexArray,
    w: FloatArray,
    *,
    order: int,
    zeros: int,
    dt: float,
) -> list[tuple[FloatArray, FloatArray]]:
    """Starting models: Levy/SK over nested bands (the hold is mild below fs/4), peak picking."""
    need = max(MIN_FIT_POINTS, 2 * (order + zeros + 1))
    f_peak = float(f[int(np.argmax(np.abs(hc) * (f <= 0.25 / dt)))])
    out: list[tuple[FloatArray, FloatArray]] = []
    for top in (0.25 / dt, 10.0 * f_peak, 3.0 * f_peak):
        sub = f <= top
        if np.count_nonzero(sub) < need:
            continue
        try:
            out.append(levy_sk(f[sub], hc[sub], w[sub], order=order, zeros=zeros))
        except (linalg.LinAlgError, ValueError):
            continue
    if order == 2 and zeros == 0:
        peak = _peak_start(f, hc)
        if peak is not None:
            out.append(peak)
    return out


def fit_frequency_response(
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    *,
    dt: float,
    latency: int,
    order: int,
    zeros: int,
    fit_delay: bool,
    unit_rad: float = MODEL_UNIT_RAD,
    n_refine: int = 3,
) -> IdentifiedModel:
    """Levy/SK (and peak-picking) starts, then nonlinear least squares on the exact response.

    Every start is scored by the weighted error of its exact discrete response; the best
    `n_refine` are refined by least squares and the best result wins. With `fit_delay`, the
    starts are made for delays of 0..4 samples.
    """
    f = frf.f_hz[mask]
    h = frf.response[mask] / unit_rad  # model units per volt
    w = weights[mask]
    omega = 2.0 * math.pi * f
    delays = np.arange(0.0, 4.01, 0.5) * dt if fit_delay else np.array([0.0])
    # Polarity from the lowest frequencies (latency removed): a constant numerator keeps it.
    hc0 = h * np.exp(1j * omega * (latency + 0.5) * dt)
    sign = 1.0 if float(np.real(hc0[: max(3, len(f) // 50)].mean())) >= 0 else -1.0
    scored: list[tuple[float, IdentifiedModel]] = []
    for tau in delays:
        hc = h * np.exp(1j * omega * ((latency + 0.5) * dt + tau))
        for num, den in _starts(f, hc, w, order=order, zeros=zeros, dt=dt):
            if zeros == 0:
                num = np.array([sign * abs(float(num[0]))])
            try:
                cand = IdentifiedModel(
                    num=tuple(num), den=tuple(den), delay_s=float(tau), unit_rad=unit_rad
                )
                err = frequency_error(cand, frf, mask, weights, dt, latency)
            except (PlantError, SysIdError, linalg.LinAlgError, ValueError):
                continue
            if math.isfinite(err):
                scored.append((err, cand))
    if not scored:
        msg = 'the frequency response could not be fitted (no stable starting model found)'
        raise SysIdError(msg)
    scored.sort(key=lambda item: item[0])
    sw = np.sqrt(w) / np.abs(h)
    best = scored[0]
    for _, start in scored[:n_refine]:
        par = _Params(start, fit_delay=fit_delay, dt=dt)

        def residual(x: FloatArray, par: _Params = par) -> FloatArray:
            hm = discrete_response(par.unpack(x), f, dt, latency) / unit_rad
            e = (hm - h) * sw
            return np.concatenate([e.real, e.imag])

        sol = optimize.least_squares(
            _safe(residual, 2 * len(f)),
            par.pack(start),
            method='trf',
            x_scale='jac',
            bounds=par.bounds(),
            max_nfev=300,
        )
        fitted = par.unpack(sol.x)
        err = frequency_error(fitted, frf, mask, weights, dt, latency)
        if math.isfinite(err) and err < best[0]:
            best = (err, fitted)
    return best[1]


def time_error(model: IdentifiedModel, record: SweepRecord, latency: int, skip: int) -> float:
    """Normalised RMS error of the simulated angle after `skip` samples [%]."""
    y = record.measured - record.measured.mean(axis=0)
    ys = simulate_output(model, record.command, record.dt, latency)
    e = (y - ys)[skip:]
    ref = y[skip:]
    return 100.0 * math.sqrt(float(np.sum(e * e)) / float(np.sum(ref * ref)))


def refine_time_domain(
    model: IdentifiedModel, record: SweepRecord, *, latency: int, fit_delay: bool, skip: int
) -> IdentifiedModel:
    """Output-error refinement: minimise ||y - G u|| over the model's parameters."""
    y = record.measured - record.measured.mean(axis=0)
    u = record.command
    scale = float(np.std(y[skip:])) or 1.0
    par = _Params(model, fit_delay=fit_delay, dt=record.dt)
    size = int(y[skip:].size)

    def residual(x: FloatArray) -> FloatArray:
        ys = simulate_output(par.unpack(x), u, record.dt, latency)
        out: FloatArray = ((y - ys)[skip:] / scale).ravel()
        return out

    fun = _safe(residual, size)
    sol = optimize.least_squares(
        fun, par.pack(model), method='trf', x_scale='jac', bounds=par.bounds(), max_nfev=200
    )
    refined = par.unpack(sol.x)
    if time_error(refined, record, latency, skip) > time_error(model, record, latency, skip):
        return model
    return refined


def fit_model(
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    record: SweepRecord,
    *,
    latency: int,
    order: int,
    zeros: int,
    fit_delay: bool,
    skip: int,
    refine: bool,
) -> ModelFit:
    """Frequency-domain fit, then the time-domain refinement, with both errors."""
    dt = record.dt
    ff = fit_frequency_response(
        frf, mask, weights, dt=dt, latency=latency, order=order, zeros=zeros, fit_delay=fit_delay
    )
    refined = (
        refine_time_domain(ff, record, latency=latency, fit_delay=fit_delay, skip=skip)
        if refine
        else ff
    )
    return ModelFit(
        frequency_fit=ff,
        refined=refined,
        freq_error_before=frequency_error(ff, frf, mask, weights, dt, latency),
        freq_error_after=frequency_error(refined, frf, mask, weights, dt, latency),
        time_error_before=time_error(ff, record, latency, skip),
        time_error_after=time_error(refined, record, latency, skip),
        refined_by_time_domain=refine,
    )
