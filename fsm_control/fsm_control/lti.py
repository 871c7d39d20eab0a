"""Discrete linear models: the exact linearization of a law, frequency responses, margins.

A law is linear wherever saturation, clamps and the ARC projection are inactive. There its
one-sample update is an affine map of (state, inputs), so probing it with unit vectors gives
the exact discrete state-space model of what `step()` computes; loop analysis therefore uses
the implemented law, not a second hand-derived copy of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_control.base import ControlLaw
from fsm_control.errors import ControlError

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


@dataclass(frozen=True, kw_only=True)
class DiscreteSS:
    """x_{k+1} = A x_k + B w_k,  z_k = C x_k + D w_k, sample time dt."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    dt: float
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = self.A.shape[0]
        if self.A.shape != (n, n) or self.B.shape[0] != n or self.C.shape[1] != n:
            msg = f'inconsistent state-space shapes A{self.A.shape} B{self.B.shape} C{self.C.shape}'
            raise ControlError(msg)
        if self.D.shape != (self.C.shape[0], self.B.shape[1]):
            msg = f'D has shape {self.D.shape}, expected {(self.C.shape[0], self.B.shape[1])}'
            raise ControlError(msg)

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    def index(self, name: str, *, output: bool) -> int:
        """Position of a named input or output."""
        names = self.outputs if output else self.inputs
        try:
            return names.index(name)
        except ValueError:
            msg = f'no {"output" if output else "input"} {name!r} in {names}'
            raise ControlError(msg) from None

    def freqresp(self, f_hz: ArrayLike) -> ComplexArray:
        """Frequency response H(e^{j w dt}), shape (len(f), outputs, inputs)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        z = np.exp(2j * math.pi * f * self.dt)
        n = self.n_states
        if n == 0:
            return np.broadcast_to(self.D.astype(complex), (len(f), *self.D.shape)).copy()
        eye = np.eye(n)
        m = z[:, None, None] * eye[None] - self.A[None]
        x = np.linalg.solve(m, np.broadcast_to(self.B, (len(f), *self.B.shape)))
        return np.asarray(self.C[None] @ x + self.D[None], dtype=complex)

    def poles(self) -> ComplexArray:
        """Eigenvalues of A."""
        return (
            np.asarray(np.linalg.eigvals(self.A), dtype=complex)
            if self.n_states
            else np.zeros(0, complex)
        )

    def is_stable(self, tol: float = 1e-12) -> bool:
        """All poles strictly inside the unit circle."""
        p = self.poles()
        return bool(np.all(np.abs(p) < 1.0 - tol))

    def simulate(self, w: ArrayLike, x0: ArrayLike | None = None) -> FloatArray:
        """Outputs for an input sequence w of shape (steps, inputs)."""
        w = np.asarray(w, dtype=float)
        x = np.zeros(self.n_states) if x0 is None else np.asarray(x0, dtype=float)
        out = np.empty((len(w), self.C.shape[0]))
        for k, wk in enumerate(w):
            out[k] = self.C @ x + self.D @ wk
            x = self.A @ x + self.B @ wk
        return out


def linearize(law: ControlLaw) -> DiscreteSS:
    """Exact discrete model of `law` in its linear region: inputs (y, r[, v]) -> command u."""
    probe = law.linear_probe()
    states = probe.probe_states()
    sizes = [s.size for s in states]
    n = int(sum(sizes))
    measured_velocity = probe.loop.velocity.source == 'measured'
    n_in = 3 if measured_velocity else 2

    def set_x(x: FloatArray) -> None:
        i = 0
        for s, size in zip(states, sizes, strict=True):
            s[...] = x[i : i + size].reshape(s.shape)
            i += size

    def get_x() -> FloatArray:
        return np.concatenate([s.ravel() for s in states]) if states else np.zeros(0)

    def run(x: FloatArray, w: FloatArray) -> tuple[FloatArray, float]:
        set_x(x)
        vel = np.array([w[2]]) if measured_velocity else None
        u = probe._step(np.array([w[0]]), np.array([w[1]]), vel)
        return get_x(), float(u[0])

    A = np.zeros((n, n))
    B = np.zeros((n, n_in))
    C = np.zeros((1, n))
    D = np.zeros((1, n_in))
    zero_x, zero_w = np.zeros(n), np.zeros(n_in)
    for i in range(n):
        e = zero_x.copy()
        e[i] = 1.0
        A[:, i], C[0, i] = run(e, zero_w)
    for j in range(n_in):
        e = zero_w.copy()
        e[j] = 1.0
        B[:, j], D[0, j] = run(zero_x, e)
    inputs = ('y', 'r', 'v') if measured_velocity else ('y', 'r')
    return DiscreteSS(A=A, B=B, C=C, D=D, dt=law.dt, inputs=inputs, outputs=('u',))


@dataclass(frozen=True, kw_only=True)
class Margins:
    """Classical margins of a loop gain L (negative feedback: 1 + L)."""

    gain_margin: float
    phase_margin_deg: float
    f_phase_crossover_hz: float
    f_gain_crossover_hz: float
    ms: float
    f_ms_hz: float

    @property
    def gain_margin_db(self) -> float:
        """Gain margin in dB (inf if the phase never crosses -180 deg)."""
        return 20.0 * math.log10(self.gain_margin) if 0 < self.gain_margin < math.inf else math.inf


LoopGain = Callable[[FloatArray], ComplexArray]


#: Points per bracket and rounds of the vectorized refinement: each round narrows every
#: bracket 31-fold at one evaluation of the loop gain for all of them (bisection asked for
#: one evaluation per halving, which made the margins 90 % of a Monte Carlo run's time).
_ZOOM_POINTS = 32
_ZOOM_ROUNDS = 5


def _zoom_roots(
    value: Callable[[FloatArray], FloatArray], lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """A sign change of `value` in each bracket [lo_i, hi_i] (geometric grid zoom, then the
    secant of the last bracket); `value` maps frequencies to real numbers, vectorized."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.size == 0:
        return lo
    t = np.linspace(0.0, 1.0, _ZOOM_POINTS)
    rows = np.arange(lo.size)
    for _ in range(_ZOOM_ROUNDS):
        x = lo[:, None] * (hi / lo)[:, None] ** t[None, :]
        v = value(x.ravel()).reshape(x.shape)
        change = np.signbit(v[:, :-1]) != np.signbit(v[:, 1:])
        j = np.argmax(change, axis=1)  # the first change (the ends bracket one)
        lo, hi = x[rows, j], x[rows, j + 1]
    vlo, vhi = value(lo), value(hi)
    with np.errstate(invalid='ignore', divide='ignore'):
        root = lo - vlo * (hi - lo) / (vhi - vlo)
    return np.where(np.isfinite(root) & (root >= lo) & (root <= hi), root, 0.5 * (lo + hi))


def _zoom_peak(value: Callable[[FloatArray], FloatArray], lo: float, hi: float) -> float:
    """The frequency of the largest `value` in [lo, hi] (a unimodal peak), by grid zoom."""
    t = np.linspace(0.0, 1.0, _ZOOM_POINTS)
    for _ in range(_ZOOM_ROUNDS):
        x = lo * (hi / lo) ** t
        i = int(np.argmax(value(x)))
        lo, hi = float(x[max(i - 1, 0)]), float(x[min(i + 1, len(x) - 1)])
    return 0.5 * (lo + hi)


def margins(loop_gain: LoopGain, dt: float, *, f_min: float = 0.01, points: int = 6000) -> Margins:
    """Gain and phase margins and the peak sensitivity of a loop gain L(f) (Hz -> complex).

    Every crossover on a dense log grid up to Nyquist, and the peak of 1/|1 + L|, are
    refined on the exact response (vectorized grid zoom); the smallest margins are returned
    (as python-control's `margin` does).
    """
    nyq = 0.5 / dt

    def at(x: float) -> complex:
        return complex(loop_gain(np.array([x]))[0])

    f = np.geomspace(f_min, nyq * (1 - 1e-9), points)
    h = np.asarray(loop_gain(f), dtype=complex)
    pm, f_pm = math.inf, math.nan
    sign = np.sign(np.abs(h) - 1.0)
    idx = np.nonzero(sign[:-1] * sign[1:] < 0)[0]
    crossings = _zoom_roots(lambda x: np.abs(loop_gain(x)) - 1.0, f[idx], f[idx + 1])
    for fc, val in zip(crossings, -np.asarray(loop_gain(crossings), complex), strict=True):
        phase = math.degrees(math.atan2(val.imag, val.real))
        if abs(phase) < abs(pm):
            pm, f_pm = phase, float(fc)
    gm, f_gm = math.inf, math.nan

    def closer(g: float) -> bool:
        return not math.isfinite(gm) or abs(math.log(g)) < abs(math.log(gm))

    im = np.sign(h.imag)
    idx = np.nonzero(im[:-1] * im[1:] < 0)[0]
    crossings = _zoom_roots(lambda x: np.asarray(loop_gain(x)).imag, f[idx], f[idx + 1])
    for fc, val in zip(crossings, np.asarray(loop_gain(crossings), complex), strict=True):
        if val.real < 0 and closer(-1.0 / val.real):
            gm, f_gm = -1.0 / val.real, float(fc)
    # At Nyquist the response is real: a crossing there counts too.
    end = at(nyq)
    if end.real < 0 and abs(end.imag) < 1e-9 * max(1.0, abs(end)) and closer(-1.0 / end.real):
        gm, f_gm = -1.0 / end.real, nyq
    s = 1.0 / np.abs(1.0 + h)
    i_ms = int(np.argmax(s))
    # The peak between the grid's neighbours of its largest point: a lightly damped loop's
    # peak is narrower than the grid (a grid maximum understated Ms near instability).
    f_ms = _zoom_peak(
        lambda x: 1.0 / np.abs(1.0 + np.asarray(loop_gain(x))),
        float(f[max(i_ms - 1, 0)]),
        float(f[min(i_ms + 1, points - 1)]),
    )
    ms_val = max(float(s[i_ms]), 1.0 / abs(1.0 + at(f_ms)))
    if ms_val > s[i_ms]:
        s_peak, f_peak = ms_val, f_ms
    else:
        s_peak, f_peak = float(s[i_ms]), float(f[i_ms])
    return Margins(
        gain_margin=gm,
        phase_margin_deg=pm,
        f_phase_crossover_hz=f_gm,
        f_gain_crossover_hz=f_pm,
        ms=s_peak,
        f_ms_hz=f_peak,
    )
