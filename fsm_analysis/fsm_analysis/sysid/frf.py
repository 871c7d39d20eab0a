"""Frequency response by Welch cross/auto spectra, with coherence (open and closed loop).

Open loop the H1 estimator from the applied command u to the measured angle y, G = S_uy / S_uu;
closed loop the indirect H1 estimator from the known excitation r, G = S_ry / S_ru, unbiased by
the sensor noise the feedback puts into u.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import signal

from fsm_analysis.errors import SysIdError
from fsm_analysis.sysid.data import (
    MAX_AUTO_NPERSEG,
    MAX_WEIGHT_COHERENCE,
    MIN_NPERSEG,
    ComplexArray,
    FloatArray,
    FrequencyResponse,
    SweepRecord,
)


def auto_nperseg(n: int) -> int:
    """Largest power of two with >= 7 Hann/50 % averages in n samples, in [1024, 8192]."""
    p = 2 ** math.floor(math.log2(max(n, 2) / 4.0))
    return int(min(MAX_AUTO_NPERSEG, max(MIN_NPERSEG, p)))


def _averages(n: int, nperseg: int) -> int:
    if n < nperseg:
        return 0
    return (n - nperseg) // (nperseg - nperseg // 2) + 1


def _spectra(
    a: FloatArray, b: FloatArray, dt: float, nperseg: int
) -> tuple[FloatArray, ComplexArray]:
    f, s = signal.csd(
        a,
        b,
        fs=1.0 / dt,
        window='hann',
        nperseg=nperseg,
        noverlap=nperseg // 2,
        detrend='constant',
        axis=0,
    )
    return np.asarray(f, dtype=float), np.asarray(s, dtype=complex)


def estimate_frf(record: SweepRecord, *, nperseg: int, skip: int = 0) -> FrequencyResponse:
    """H1 (open loop) or indirect H1 via the excitation (closed loop), with coherence."""
    u = record.command[skip:]
    y = record.measured[skip:]
    dt = record.dt
    if record.closed_loop:
        if record.excitation is None:
            msg = (
                'closed-loop record without the excitation signal: the estimate G = S_ry/S_ru '
                'needs r (controller/state effort of mode excite at every sample)'
            )
            raise SysIdError(msg)
        r = record.excitation[skip:]
        f, s_ry = _spectra(r, y, dt, nperseg)
        _, s_ru = _spectra(r, u, dt, nperseg)
        _, s_rr = _spectra(r, r, dt, nperseg)
        _, s_uu = _spectra(u, u, dt, nperseg)
        _, s_yy = _spectra(y, y, dt, nperseg)
        rr, uu, yy = s_rr.real, s_uu.real, s_yy.real

        def combined(ry: ComplexArray, ru: ComplexArray, r2: Any, u2: Any, y2: Any) -> Any:
            with np.errstate(divide='ignore', invalid='ignore'):
                g_ry = np.abs(ry) ** 2 / (r2 * y2)
                g_ru = np.abs(ru) ** 2 / (r2 * u2)
                # Relative variance of a ratio of two estimates adds: (1-g)/g = sum of both.
                q = (1.0 - g_ry) / g_ry + (1.0 - g_ru) / g_ru
                return np.nan_to_num(1.0 / (1.0 + q), nan=0.0)

        with np.errstate(divide='ignore', invalid='ignore'):
            per_axis = np.nan_to_num(s_ry / s_ru)
            joint = np.nan_to_num(s_ry.sum(axis=1) / s_ru.sum(axis=1))
        per_coh = combined(s_ry, s_ru, rr, uu, yy)
        coh = combined(
            s_ry.sum(axis=1), s_ru.sum(axis=1), rr.sum(axis=1), uu.sum(axis=1), yy.sum(axis=1)
        )
        ref_psd = rr.sum(axis=1)
        estimator = 'closed loop: indirect H1 from the excitation r, G = S_ry / S_ru'
    else:
        f, s_uy = _spectra(u, y, dt, nperseg)
        _, s_uu = _spectra(u, u, dt, nperseg)
        _, s_yy = _spectra(y, y, dt, nperseg)
        uu, yy = s_uu.real, s_yy.real
        with np.errstate(divide='ignore', invalid='ignore'):
            per_axis = np.nan_to_num(s_uy / uu)
            joint = np.nan_to_num(s_uy.sum(axis=1) / uu.sum(axis=1))
            per_coh = np.nan_to_num(np.abs(s_uy) ** 2 / (uu * yy))
            coh = np.nan_to_num(np.abs(s_uy.sum(axis=1)) ** 2 / (uu.sum(axis=1) * yy.sum(axis=1)))
        ref_psd = uu.sum(axis=1)
        estimator = 'open loop: H1 from the command u, G = S_uy / S_uu'
    n_axes = u.shape[1]
    return FrequencyResponse(
        f_hz=f,
        response=np.asarray(joint, dtype=complex),
        coherence=np.clip(np.asarray(coh, dtype=float), 0.0, 1.0),
        per_axis=np.asarray(per_axis, dtype=complex),
        per_axis_coherence=np.clip(np.asarray(per_coh, dtype=float), 0.0, 1.0),
        reference_psd=np.asarray(ref_psd, dtype=float),
        estimator=estimator,
        nperseg=nperseg,
        averages=_averages(len(u), nperseg) * n_axes,
        axes=record.axes,
    )


def excited_band(f_hz: FloatArray, psd: FloatArray, *, floor: float = 1e-4) -> tuple[float, float]:
    """Band where the excitation's PSD is within `floor` of its maximum [Hz]."""
    pos = f_hz > 0
    if not np.any(pos) or not np.max(psd[pos]) > 0:
        return float('nan'), float('nan')
    on = pos & (psd >= floor * np.max(psd[pos]))
    return float(f_hz[on].min()), float(f_hz[on].max())


def coherence_weights(coherence: FloatArray) -> FloatArray:
    """gamma^2 / (1 - gamma^2): the inverse relative variance of an H1 estimate."""
    g = np.clip(coherence, 0.0, MAX_WEIGHT_COHERENCE)
    out: FloatArray = g / (1.0 - g)
    return out
