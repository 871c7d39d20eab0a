"""Excitation for system identification (paper section 2.1: the white-noise sweep).

Mode `excite` drives the mirror with a known, seeded, band-limited excitation e_k [V]:

- open loop (`excite.closed_loop: false`, the paper's sweep of the open-loop mirror):
  u_k = sat(u0 + r_k e_k), u0 = the command at the switch (the operating point is held);
  the PID and the velocity feedback keep their states running but do not act;
- closed loop (`excite.closed_loop: true`): the loop of the other modes stays closed and the
  excitation is added on top, u_k = sat(mu_k - alpha v_k + r_k e_k).

r_k is a raised-cosine fade-in over `excite.ramp_s`, so entering the mode is bumpless; leaving
it is bumpless by the base class (the last command goes into the successor's integrator).

Signals, one period of `excite.period_s` (P samples) computed once and then repeated:

- white: periodic band-limited white noise -- flat amplitude on every FFT bin of the period in
  [f_lo, f_hi], random phases (a random-phase multisine: exactly white in the band, exactly
  zero outside, nearly Gaussian, crest factor ~3.5), scaled to the peak `excite.amplitude`;
- chirp: logarithmic sweep f_lo -> f_hi over the period, sin(2 pi f_lo T / ln(R) (R^(t/T) - 1))
  with R = f_hi/f_lo, its ends tapered (Tukey, 2.5 % each side) so that the repetition is
  continuous; peak `excite.amplitude`.

The last axis of the law's shape is the mirror axis (tip, tilt); each axis gets its own
sequence (white: its own random stream of `excite.seed`; chirp: the sweep shifted by P/n_axes
per axis), so the excitations of the axes are uncorrelated, and every lane of the offline
engine gets the same excitation as the node. The sequence is a pure function of the seed, the
sample time and the section: the same run gives bitwise the same excitation.

The law's add-on state is the sample counter of each element (its index into the period), the
held operating point u0 and the last excitation value. The excitation of the last sample is
published as the law's `disturbance_estimate` (controller/state effort): it is the known input
injected at the plant input, which closed-loop identification needs (G = S_ry / S_ru).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Hashable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np

from fsm_control.base import ControlLaw, FloatArray, Handover
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError
from fsm_control.registry import register
from fsm_msgs_py.paramspec import param

ExciteSignal = Literal['white', 'chirp']
ExciteAxes = Literal['both', 'tip', 'tilt']
SIGNALS: tuple[str, ...] = ('white', 'chirp')
AXES_CHOICES: tuple[str, ...] = ('both', 'tip', 'tilt')
#: Stream id that separates the excitation's random numbers from other uses of a seed.
EXCITE_STREAM = 0x65786369
#: Longest period accepted [s] (the period is held in memory: 2 axes x 8 bytes per sample).
MAX_PERIOD_S = 120.0
#: Automatic upper band edge as a fraction of the control rate (1 kHz at 5 kHz).
AUTO_F_HI_FRACTION = 0.2
#: Fraction of the chirp period tapered at each end.
CHIRP_TAPER = 0.025


@dataclass(frozen=True, kw_only=True)
class ExciteConfig:
    """Parameters `excite.*`."""

    signal: ExciteSignal = param(
        'white',
        'white: periodic band-limited white noise (random-phase multisine); chirp: log sweep',
        choices=SIGNALS,
    )
    amplitude: float = param(
        1.0, 'Peak of the excitation (the command limit still applies)', unit='V', min=0.0
    )
    f_lo: float = param(1.0, 'Lower edge of the excitation band', unit='Hz', min=0.0)
    f_hi: float = param(
        0.0, 'Upper edge of the excitation band; 0 = 0.2 x the control rate', unit='Hz', min=0.0
    )
    period_s: float = param(
        10.0,
        'Length of one period of the excitation (white: noise period; chirp: sweep time)',
        unit='s',
        min=0.0,
        max=MAX_PERIOD_S,
    )
    seed: int = param(0, 'Seed of the white noise (each axis has its own stream)', min=0)
    closed_loop: bool = param(
        False,
        'false: open loop, u = u0 + e (u0 = command at the switch); '
        'true: the PID loop stays closed and e is added to its command',
    )
    ramp_s: float = param(0.1, 'Raised-cosine fade-in of the excitation', unit='s', min=0.0)
    axes: ExciteAxes = param('both', 'Axes to excite: both, tip or tilt', choices=AXES_CHOICES)

    def __post_init__(self) -> None:
        if self.signal not in SIGNALS:
            msg = f"excite.signal must be 'white' or 'chirp', got {self.signal!r}"
            raise ConfigError(msg)
        if self.axes not in AXES_CHOICES:
            msg = f"excite.axes must be 'both', 'tip' or 'tilt', got {self.axes!r}"
            raise ConfigError(msg)
        for name in ('amplitude', 'f_lo', 'f_hi', 'period_s', 'ramp_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                msg = f'excite.{name} must be a number, got {value!r}'
                raise ConfigError(msg)
            if not math.isfinite(value):
                msg = f'excite.{name} must be finite, got {value}'
                raise ConfigError(msg)
        if not self.amplitude > 0:
            msg = f'excite.amplitude must be > 0 V, got {self.amplitude:g}'
            raise ConfigError(msg)
        if not self.f_lo > 0:
            msg = f'excite.f_lo must be > 0 Hz, got {self.f_lo:g}'
            raise ConfigError(msg)
        if self.f_hi < 0:
            msg = f'excite.f_hi must be >= 0 Hz (0: automatic), got {self.f_hi:g}'
            raise ConfigError(msg)
        if self.f_hi and not self.f_hi > self.f_lo:
            msg = f'excite.f_hi must be above excite.f_lo, got {self.f_hi:g} <= {self.f_lo:g}'
            raise ConfigError(msg)
        if not 0 < self.period_s <= MAX_PERIOD_S:
            msg = f'excite.period_s must be in (0, {MAX_PERIOD_S:g}] s, got {self.period_s:g}'
            raise ConfigError(msg)
        if not 0 <= self.ramp_s <= self.period_s:
            msg = f'excite.ramp_s must be in [0, excite.period_s], got {self.ramp_s:g}'
            raise ConfigError(msg)
        seed = self.seed
        whole = isinstance(seed, numbers.Integral) or (
            isinstance(seed, numbers.Real) and math.isfinite(seed) and int(seed) == seed
        )
        if isinstance(seed, bool) or not whole or seed < 0:
            msg = f'excite.seed must be an integer >= 0, got {self.seed!r}'
            raise ConfigError(msg)
        if not isinstance(self.closed_loop, bool):
            msg = f'excite.closed_loop must be true or false, got {self.closed_loop!r}'
            raise ConfigError(msg)

    def band(self, dt: float) -> tuple[float, float]:
        """(f_lo, f_hi) in Hz at sample time `dt` (f_hi = 0 resolved)."""
        f_hi = self.f_hi if self.f_hi > 0 else AUTO_F_HI_FRACTION / dt
        return float(self.f_lo), float(f_hi)

    def period_samples(self, dt: float) -> int:
        """Samples in one period."""
        return max(1, round(self.period_s / dt))


def check_excitation(loop: LoopConfig, config: ExciteConfig) -> None:
    """Combinations of the band and period with the control rate (raise ConfigError)."""
    dt = loop.dt
    f_lo, f_hi = config.band(dt)
    nyquist = 0.5 / dt
    if f_hi >= nyquist:
        msg = f'excite.f_hi must be below the Nyquist frequency {nyquist:g} Hz, got {f_hi:g}'
        raise ConfigError(msg)
    if f_lo >= f_hi:
        msg = f'excite.f_lo {f_lo:g} Hz must be below the upper band edge {f_hi:g} Hz'
        raise ConfigError(msg)
    n = config.period_samples(dt)
    if n < 64:
        msg = f'excite.period_s {config.period_s:g} s is only {n} samples; need at least 64'
        raise ConfigError(msg)
    if config.signal == 'white':
        df = 1.0 / (n * dt)
        k_lo, k_hi = math.ceil(f_lo / df - 1e-9), math.floor(f_hi / df + 1e-9)
        if k_hi < k_lo:
            msg = (
                f'excite: no frequency of the {config.period_s:g} s period (spacing {df:g} Hz) '
                f'lies in [{f_lo:g}, {f_hi:g}] Hz; widen the band or lengthen excite.period_s'
            )
            raise ConfigError(msg)


def _white(config: ExciteConfig, dt: float, axis: int) -> FloatArray:
    n = config.period_samples(dt)
    f_lo, f_hi = config.band(dt)
    df = 1.0 / (n * dt)
    k = np.arange(n // 2 + 1)
    band = (k >= math.ceil(f_lo / df - 1e-9)) & (k <= math.floor(f_hi / df + 1e-9))
    if n % 2 == 0:
        band[-1] = False  # the Nyquist bin cannot carry an arbitrary phase
    rng = np.random.default_rng(np.random.SeedSequence([int(config.seed), EXCITE_STREAM, axis]))
    phase = rng.uniform(0.0, 2.0 * math.pi, int(band.sum()))
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    spectrum[band] = np.exp(1j * phase)
    x = np.fft.irfft(spectrum, n=n)
    peak = float(np.max(np.abs(x)))
    out: FloatArray = x * (config.amplitude / peak)
    return out


def _chirp(config: ExciteConfig, dt: float, axis: int, n_axes: int) -> FloatArray:
    n = config.period_samples(dt)
    f_lo, f_hi = config.band(dt)
    t = np.arange(n) * dt
    period = n * dt
    ratio = f_hi / f_lo
    phase = 2.0 * math.pi * f_lo * period / math.log(ratio) * (np.power(ratio, t / period) - 1.0)
    x = np.sin(phase)
    m = max(1, round(CHIRP_TAPER * n))
    ramp = 0.5 * (1.0 - np.cos(math.pi * np.arange(m) / m))
    x[:m] *= ramp
    x[n - m :] *= ramp[::-1]
    out: FloatArray = config.amplitude * np.roll(x, (axis * n) // max(1, n_axes))
    return out


@lru_cache(maxsize=8)
def excitation_table(config: ExciteConfig, dt: float, n_axes: int) -> FloatArray:
    """One period of the excitation of every axis, shape (P, n_axes) [V] (read-only, cached).

    Before the fade-in and the axis selection: `excitation_signal` applies those.
    """
    cols = [
        _white(config, dt, a) if config.signal == 'white' else _chirp(config, dt, a, n_axes)
        for a in range(n_axes)
    ]
    table = np.ascontiguousarray(np.stack(cols, axis=1))
    table.flags.writeable = False
    return table


def axis_mask(config: ExciteConfig, n_axes: int) -> FloatArray:
    """1 for the excited axes, 0 for the others."""
    mask = np.zeros(n_axes)
    if config.axes == 'both':
        mask[:] = 1.0
    else:
        i = 0 if config.axes == 'tip' else 1
        if i < n_axes:
            mask[i] = 1.0
    return mask


def fade_in(config: ExciteConfig, dt: float, k: FloatArray) -> FloatArray:
    """Raised-cosine fade-in factor at sample counts `k` (1 after `excite.ramp_s`)."""
    n_ramp = round(config.ramp_s / dt)
    if n_ramp <= 0:
        return np.ones_like(k)
    x = np.minimum(k, n_ramp) * (math.pi / n_ramp)
    out: FloatArray = 0.5 * (1.0 - np.cos(x))
    return out


def excitation_signal(
    config: ExciteConfig, dt: float, n_samples: int, n_axes: int = 2
) -> FloatArray:
    """The excitation e_k the law adds, samples 0..n-1 after entering the mode, (n, n_axes) [V].

    What the law commands in open loop from rest (before the command limit), and what the
    identification can regenerate from the section alone.
    """
    table = excitation_table(config, dt, n_axes)
    k = np.arange(int(n_samples), dtype=float)
    idx = np.arange(int(n_samples)) % table.shape[0]
    out: FloatArray = (
        table[idx] * axis_mask(config, n_axes)[None, :] * fade_in(config, dt, k)[:, None]
    )
    return out


@register
class ExcitationLaw(ControlLaw):
    """Identification mode: seeded white noise or log chirp, open loop or on top of the PID."""

    # The control laws count up from 0 (pid, dob, arc); 7 is this mode's (issue 7) own id.
    mode = 'excite'
    mode_id = 7
    config_type = ExciteConfig
    summary = 'System identification: band-limited white noise or log chirp, open or closed loop'
    config: ExciteConfig

    @classmethod
    def check(cls, loop: LoopConfig, config: Any) -> None:
        check_excitation(loop, config)

    def _setup(self) -> None:
        cfg = self.config
        n_axes = self.shape[-1] if self.shape else 1
        self._table = excitation_table(cfg, self.dt, n_axes)
        self._period = int(self._table.shape[0])
        self._flat = self._table.reshape(-1)
        # Flat index of each element's axis column, and the axis selection, per element.
        self._col = np.broadcast_to(np.arange(n_axes), self.shape).astype(np.intp)
        self._mask = np.broadcast_to(axis_mask(cfg, n_axes), self.shape).copy()
        self._n_ramp = round(cfg.ramp_s / self.dt)
        self._open = not cfg.closed_loop
        self._active = True
        # Add-on state: sample counter (float holds integers exactly to 2^53), operating point,
        # last excitation value.
        self._count = np.zeros(self.shape)
        self._bias = np.zeros(self.shape)
        self._exc = np.zeros(self.shape)

    def _addon_states(self) -> list[FloatArray]:
        return [self._count, self._bias, self._exc]

    @property
    def disturbance_estimate(self) -> FloatArray:
        """The excitation e_k of the last sample [V] (after fade-in and axis selection)."""
        return self._exc

    @property
    def sample_count(self) -> FloatArray:
        """Samples since the excitation started, per element."""
        return self._count

    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        k = self._count
        exc = self._exc
        if self._active:
            idx = np.remainder(k, self._period).astype(np.intp)
            idx *= self._table.shape[1]
            idx += self._col
            np.take(self._flat, idx, out=exc)
            exc *= self._mask
            if self._n_ramp > 0 and float(k.min()) < self._n_ramp:
                exc *= 0.5 * (1.0 - np.cos(np.minimum(k, self._n_ramp) * (math.pi / self._n_ramp)))
            k += 1.0
        else:
            exc[...] = 0.0
        if not self._open:
            return exc.copy()
        # Open loop: cancel the loop's own terms, u_unsat = u0 + e.
        c: FloatArray = self._bias + exc - mu + self._alpha * v
        return c

    def _init_addon(self, h: Handover) -> FloatArray:
        self._count[...] = 0.0
        self._exc[...] = 0.0
        # Open loop holds the command applied at the switch as the operating point; the
        # base class moves any difference into the integrator (which does not act here).
        self._bias[...] = h.u if self._open else 0.0
        return np.zeros(self.shape)

    def _addon_key(self) -> Hashable:
        # The sequence depends on the sample time and excite.* only: another gain change keeps
        # the excitation running where it is.
        return (type(self), self.loop.dt, self.config)

    def _disable_nonlinear(self) -> None:
        # The excitation is an exogenous input, not loop dynamics: the linear model has none.
        self._active = False

    def probe_states(self) -> list[FloatArray]:
        """The loop's states without the excitation's counter, operating point and value."""
        own = {id(s) for s in self._addon_states()}
        return [s for s in super().probe_states() if id(s) not in own]
