"""Mount transmissibility from the vibration table to the mirror base.

The FSM sits on a fixture modelled as a single-degree-of-freedom base-excited mount:

    T(s) = (2 zeta wn s + wn^2) / (s^2 + 2 zeta wn s + wn^2),   wn = 2 pi f_n

from table acceleration to mirror-base acceleration. It amplifies about 1/(2 zeta) around
f_n and isolates above sqrt(2) f_n. The paper measured 5 g at the table and 1.8 g at the
mirror; with the `paper-table` profile the default 22 Hz / 0.05 mount reproduces that.

Discretization: triangle-hold (non-causal first-order hold) equivalent, i.e. the exact
sampled response of T(s) to the table acceleration interpolated linearly between samples
(the same assumption the replay source makes). Poles are exact (z = exp(p dt)), DC gain is
exactly 1 and there is no phase error; the magnitude follows T(jw) times the linear
interpolation's sinc^2(f dt) droop: 0.5 % low at 200 Hz, 3.3 % at 500 Hz for dt = 0.2 ms,
where |T| is already -46 dB. No second-order discrete filter is within 1 % of T(jw) up to
500 Hz at 5 kHz (bilinear with prewarping at f_n: 0.9 % at 200 Hz, 4 % at 500 Hz).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import integrate, signal

from fsm_vibration._blocks import FloatArray, check_dt, check_n_axes
from fsm_vibration.errors import NyquistError, VibrationError
from fsm_vibration.profiles import PsdProfile

#: The mount is started this many decay time constants 1/(zeta wn) before sample 0, so its
#: state is stationary when the stream begins (residual transient exp(-10) = 4.5e-5).
WARMUP_TIME_CONSTANTS = 10.0


@dataclass(frozen=True, kw_only=True)
class MountConfig:
    """Single-DOF base-excitation mount: natural frequency [Hz] and damping ratio [-]."""

    f_n_hz: float = 22.0
    zeta: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.f_n_hz) and self.f_n_hz > 0.0):
            msg = f'mount natural frequency must be finite and > 0 Hz, got {self.f_n_hz!r}'
            raise VibrationError(msg)
        if not (math.isfinite(self.zeta) and self.zeta > 0.0):
            # zeta = 0 would make the resonance infinite and the stream never stationary.
            msg = f'mount damping ratio must be finite and > 0, got {self.zeta!r}'
            raise VibrationError(msg)

    @property
    def omega_n(self) -> float:
        """Natural angular frequency [rad/s]."""
        return 2.0 * math.pi * self.f_n_hz

    @property
    def decay_time_s(self) -> float:
        """Slowest decay time constant [s]: 1/(zeta wn), or the slow real pole if zeta > 1."""
        z = self.zeta
        rate = z if z <= 1.0 else z - math.sqrt(z * z - 1.0)
        return 1.0 / (rate * self.omega_n)

    def transmissibility(self, f: float | NDArray[Any]) -> NDArray[np.complex128]:
        """Analytic T(j 2 pi f) at `f` [Hz], complex, table -> mirror-base acceleration."""
        s = 2j * np.pi * np.asarray(f, dtype=np.float64)
        wn, z = self.omega_n, self.zeta
        return np.asarray(
            (2 * z * wn * s + wn**2) / (s**2 + 2 * z * wn * s + wn**2), dtype=np.complex128
        )

    def discrete(self, dt: float) -> tuple[FloatArray, FloatArray]:
        """Triangle-hold discretization (b, a) of T(s) for sample time `dt` (a[0] = 1)."""
        dt = check_dt(dt)
        nyquist = 0.5 / dt
        if self.f_n_hz >= nyquist:
            msg = (
                f'mount resonance {self.f_n_hz} Hz is not below the Nyquist frequency '
                f'{nyquist:g} Hz of dt={dt:g} s'
            )
            raise NyquistError(msg)
        wn, z = self.omega_n, self.zeta
        num_d, den_d, _ = signal.cont2discrete(
            ([2 * z * wn, wn**2], [1.0, 2 * z * wn, wn**2]), dt, method='foh'
        )
        b = np.asarray(num_d, dtype=np.float64).ravel()
        a = np.asarray(den_d, dtype=np.float64).ravel()
        return b / a[0], a / a[0]


def mirror_ms_g2(profile: PsdProfile, mount: MountConfig) -> float:
    """Mean square at the mirror base [g^2]: integral of psd(f) |T(f)|^2 (frequency domain)."""

    def integrand(f: float) -> float:
        return float(profile.psd(f) * abs(complex(mount.transmissibility(f))) ** 2)

    total = 0.0
    for (f1, _), (f2, _) in itertools.pairwise(profile.breakpoints):
        # Resonance peak inside a segment: tell quad where it is (half-power width 2 zeta f_n).
        peaks = [p for p in (mount.f_n_hz,) if f1 < p < f2]
        value, _err = integrate.quad(
            integrand, f1, f2, points=peaks or None, limit=500, epsrel=1e-10
        )
        total += float(value)
    return total


def mirror_rms_g(profile: PsdProfile, mount: MountConfig) -> float:
    """RMS at the mirror base [g] of `profile` seen through `mount` (frequency domain)."""
    return math.sqrt(mirror_ms_g2(profile, mount))


class MountFilter:
    """Streaming discrete mount filter over `n_axes` independent axes.

    State is carried between calls; the sources call `process` on their fixed internal
    blocks, which makes streamed output bitwise equal to a single long run.
    """

    def __init__(self, mount: MountConfig, *, dt: float, n_axes: int = 2) -> None:
        self.mount = mount
        self.dt = check_dt(dt)
        self.n_axes = check_n_axes(n_axes)
        self.b, self.a = mount.discrete(self.dt)
        self._zi_unit = np.asarray(signal.lfilter_zi(self.b, self.a), dtype=np.float64)
        self._zi: FloatArray = np.zeros((len(self.a) - 1, self.n_axes))

    @property
    def warmup_samples(self) -> int:
        """Samples after which a start transient has decayed to exp(-10)."""
        return math.ceil(WARMUP_TIME_CONSTANTS * self.mount.decay_time_s / self.dt)

    def reset(self, initial: FloatArray | None = None) -> None:
        """Zero state, or the steady state for a constant input `initial` (one value per axis)."""
        if initial is None:
            self._zi = np.zeros((len(self.a) - 1, self.n_axes))
            return
        x0 = np.asarray(initial, dtype=np.float64).reshape(-1)
        if x0.shape != (self.n_axes,):
            msg = f'initial input must have {self.n_axes} values, got shape {x0.shape}'
            raise VibrationError(msg)
        self._zi = self._zi_unit[:, None] * x0[None, :]

    def process(self, x: FloatArray) -> FloatArray:
        """Filter a block, shape (n, n_axes), continuing from the carried state."""
        block = np.asarray(x, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != self.n_axes:
            msg = f'mount filter expects shape (n, {self.n_axes}), got {block.shape}'
            raise VibrationError(msg)
        y, self._zi = signal.lfilter(self.b, self.a, block, axis=0, zi=self._zi)
        return np.asarray(y, dtype=np.float64)
