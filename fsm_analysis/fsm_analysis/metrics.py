"""Error metrics as the paper defines them, and spectra.

MAX is the largest |e|, MEAN the mean of |e| ("average deviation"), RMS the root mean square,
each over the samples after the settling time. Spectra: Welch PSD/ASD for plots and peaks;
the cumulative RMS over frequency comes from the whole-record periodogram, for which
Parseval holds exactly (its value at the top frequency is the time-domain RMS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class ErrorMetrics:
    """MAX, MEAN, RMS of one error record [same unit as the record]."""

    max: float
    mean: float
    rms: float

    def scaled(self, factor: float) -> ErrorMetrics:
        """Unit change (e.g. rad -> urad with 1e6)."""
        return ErrorMetrics(max=self.max * factor, mean=self.mean * factor, rms=self.rms * factor)

    def as_dict(self) -> dict[str, float]:
        """{'max': ..., 'mean': ..., 'rms': ...}."""
        return {'max': self.max, 'mean': self.mean, 'rms': self.rms}


def error_metrics(error: ArrayLike) -> ErrorMetrics:
    """Metrics of a 1-D error record."""
    e = np.asarray(error, dtype=float)
    if e.ndim != 1 or e.size == 0:
        msg = f'need a non-empty 1-D record, got shape {e.shape}'
        raise ValueError(msg)
    a = np.abs(e)
    return ErrorMetrics(
        max=float(a.max()), mean=float(a.mean()), rms=float(math.sqrt(np.mean(e * e)))
    )


def mean_metrics(records: list[FloatArray]) -> ErrorMetrics:
    """Metrics averaged over several realizations (seeds x axes): mean of each metric."""
    ms = [error_metrics(r) for r in records]
    return ErrorMetrics(
        max=float(np.mean([m.max for m in ms])),
        mean=float(np.mean([m.mean for m in ms])),
        rms=float(np.mean([m.rms for m in ms])),
    )


@dataclass(frozen=True, kw_only=True)
class Spectrum:
    """One-sided spectra of a record (or the mean over records)."""

    f_hz: FloatArray
    psd: FloatArray
    f_cum_hz: FloatArray
    cumulative_rms: FloatArray

    @property
    def asd(self) -> FloatArray:
        """Amplitude spectral density sqrt(PSD)."""
        return np.sqrt(self.psd)

    def peaks(self, count: int = 3, *, f_min: float = 1.0) -> list[float]:
        """Frequencies of the `count` most prominent ASD peaks above `f_min` (largest first)."""
        mask = self.f_hz >= f_min
        f, a = self.f_hz[mask], np.log10(np.maximum(self.asd[mask], 1e-300))
        idx, _props = signal.find_peaks(a, prominence=0.05)
        if len(idx) == 0:
            return [float(f[int(np.argmax(a))])] if len(f) else []
        order = np.argsort(-a[idx])
        return [float(f[idx[i]]) for i in order[:count]]

    def peak_frequency(self, *, f_min: float = 1.0, f_max: float | None = None) -> float:
        """Frequency of the largest ASD value in [f_min, f_max]."""
        mask = self.f_hz >= f_min
        if f_max is not None:
            mask &= self.f_hz <= f_max
        return float(self.f_hz[mask][int(np.argmax(self.psd[mask]))])

    def band_rms(self, f_lo: float, f_hi: float) -> float:
        """RMS in a band from the cumulative RMS (exact periodogram)."""
        c2 = self.cumulative_rms**2
        lo = float(np.interp(f_lo, self.f_cum_hz, c2))
        hi = float(np.interp(f_hi, self.f_cum_hz, c2))
        return math.sqrt(max(hi - lo, 0.0))


def periodogram_cumulative(x: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Frequencies and cumulative mean square from the one-sided periodogram (exact Parseval)."""
    n = len(x)
    X = np.fft.rfft(x)
    p = np.abs(X) ** 2 / (n * n)
    # one-sided: double everything but DC and (for even n) Nyquist
    p[1 : (n + 1) // 2] *= 2.0
    f = np.asarray(np.fft.rfftfreq(n, dt), dtype=float)
    return f, np.cumsum(p)


def spectrum(records: list[FloatArray], dt: float, *, nperseg: int | None = None) -> Spectrum:
    """Welch PSD and exact cumulative RMS, averaged over records of equal length."""
    if not records:
        msg = 'need at least one record'
        raise ValueError(msg)
    n = min(len(r) for r in records)
    seg = nperseg or int(min(n, 2 ** round(math.log2(max(16, 1.0 / dt)))))  # ~1 Hz bins
    psds = []
    cums = []
    f_cum = np.zeros(0)
    f = np.zeros(0)
    for r in records:
        x = np.asarray(r[:n], dtype=float)
        f, p = signal.welch(x, fs=1.0 / dt, nperseg=seg, detrend=False, scaling='density')
        psds.append(p)
        f_cum, c = periodogram_cumulative(x, dt)
        cums.append(c)
    return Spectrum(
        f_hz=f,
        psd=np.mean(psds, axis=0),
        f_cum_hz=f_cum,
        cumulative_rms=np.sqrt(np.mean(cums, axis=0)),
    )
