"""The identification pipeline: a sweep record in, an identified and corrected model out."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from fsm_analysis.errors import SysIdError
from fsm_analysis.sysid.data import (
    AUTO_F_MAX_FRACTION,
    DEFAULT_LATENCY_SAMPLES,
    MIN_AVERAGES,
    MIN_EXCITATION_RMS,
    MIN_FIT_POINTS,
    MIN_SAMPLES,
    FloatArray,
    SweepRecord,
    SysIdOptions,
    SysIdResult,
)
from fsm_analysis.sysid.feedback import design_feedback
from fsm_analysis.sysid.fit import fit_model
from fsm_analysis.sysid.frf import auto_nperseg, coherence_weights, estimate_frf, excited_band


def _excited_axes(ref: FloatArray, axes: tuple[str, ...]) -> list[int]:
    rms = np.sqrt(np.mean((ref - ref.mean(axis=0)) ** 2, axis=0))
    return [i for i in range(len(axes)) if rms[i] > MIN_EXCITATION_RMS]


def _select_axes(record: SweepRecord, keep: Sequence[int]) -> SweepRecord:
    idx = list(keep)
    return replace(
        record,
        command=record.command[:, idx],
        measured=record.measured[:, idx],
        excitation=None if record.excitation is None else record.excitation[:, idx],
        axes=tuple(record.axes[i] for i in idx),
    )


def identify(record: SweepRecord, options: SysIdOptions | None = None) -> SysIdResult:
    """Identify the mirror from a sweep record (see the module docstring)."""
    opt = options or SysIdOptions()
    dt = record.dt
    notes = list(record.notes)
    skip = round(opt.skip_s / dt)
    n_eff = record.n_samples - skip
    nperseg = int(opt.nperseg) if opt.nperseg else auto_nperseg(n_eff)
    need = max(MIN_SAMPLES, nperseg + (MIN_AVERAGES - 1) * (nperseg - nperseg // 2))
    if n_eff < need:
        msg = (
            f'record too short: {max(n_eff, 0)} samples ({max(n_eff, 0) * dt:.3g} s) after '
            f'skipping {opt.skip_s:g} s, need at least {need} ({need * dt:.3g} s) for '
            f'{MIN_AVERAGES} averages of {nperseg}-sample segments; record longer'
        )
        raise SysIdError(msg)
    # Excitation present, and on which axes.
    if record.closed_loop and record.excitation is None:
        msg = (
            'closed-loop record without the excitation signal r: G = S_ry/S_ru needs it '
            '(record controller/state at every sample, state_every = 1)'
        )
        raise SysIdError(msg)
    ref = (
        record.excitation
        if record.closed_loop and record.excitation is not None
        else record.command
    )
    keep = _excited_axes(ref[skip:], record.axes)
    if not keep:
        what = 'excitation signal' if record.closed_loop else 'command'
        rms = float(np.sqrt(np.mean((ref[skip:] - ref[skip:].mean(axis=0)) ** 2)))
        msg = (
            f'no excitation: the {what} is constant (RMS variation {rms:.3g} V) on every axis; '
            'run the excite mode (fsm-launch --mode excite, or fsm-ctl mode excite)'
        )
        raise SysIdError(msg)
    if len(keep) < len(record.axes):
        dropped = [a for i, a in enumerate(record.axes) if i not in keep]
        notes.append(f'not excited, left out: {", ".join(dropped)}')
        record = _select_axes(record, keep)
    y_rms = np.sqrt(np.mean((record.measured[skip:] - record.measured[skip:].mean(axis=0)) ** 2))
    if not y_rms > 0:
        msg = 'the measured angle does not move: no response to the excitation (sensor off?)'
        raise SysIdError(msg)
    lim = float(np.max(np.abs(record.command)))
    sat = float(np.mean(np.abs(record.command[skip:]) >= lim * (1 - 1e-12)))
    if sat > 0.01 and lim > 0:
        notes.append(
            f'{100 * sat:.1f} % of the commands sit at {lim:g} V (the limit?): '
            'lower excite.amplitude'
        )
    latency = (
        int(opt.latency_samples)
        if opt.latency_samples is not None
        else (
            int(record.latency_samples)
            if record.latency_samples is not None
            else DEFAULT_LATENCY_SAMPLES
        )
    )
    frf = estimate_frf(record, nperseg=nperseg, skip=skip)
    # Fit band: the excitation's, within (2 df, 0.45 fs), narrowed by the options.
    df = 1.0 / (nperseg * dt)
    lo, hi = record.band if record.band is not None else excited_band(frf.f_hz, frf.reference_psd)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, math.inf
    lo = max(lo, 2.0 * df, opt.f_min or 0.0)
    hi = min(hi, AUTO_F_MAX_FRACTION / dt, opt.f_max or math.inf)
    band = (frf.f_hz >= lo) & (frf.f_hz <= hi)
    if not np.any(band):
        msg = f'fit band {lo:g}..{hi:g} Hz holds no frequency of the {df:.3g} Hz grid'
        raise SysIdError(msg)
    good = band & (frf.coherence >= opt.min_coherence)
    n_params = opt.order + opt.zeros + 1 + (1 if opt.fit_delay else 0)
    if np.count_nonzero(good) < max(MIN_FIT_POINTS, 2 * n_params):
        med = float(np.median(frf.coherence[band]))
        msg = (
            f'coherence too low: only {int(np.count_nonzero(good))} of '
            f'{int(np.count_nonzero(band))} frequencies in {lo:.3g}..{hi:.3g} Hz reach '
            f'{opt.min_coherence:g} (median {med:.2f}); raise excite.amplitude, record longer '
            'or check that the command reaches the mirror'
        )
        raise SysIdError(msg)
    covered = float(np.count_nonzero(good)) / float(np.count_nonzero(band))
    if covered < 0.5:
        notes.append(
            f'only {100 * covered:.0f} % of the fit band has coherence >= {opt.min_coherence:g}'
        )
    weights = coherence_weights(frf.coherence)
    if opt.log_weighting:
        # Equal weight per decade: the linear Welch grid would give the top decade 90 %.
        weights = weights * np.where(frf.f_hz > 0, 1.0 / np.maximum(frf.f_hz, 1e-300), 0.0)
    fit = fit_model(
        frf,
        good,
        weights,
        record,
        latency=latency,
        order=opt.order,
        zeros=opt.zeros,
        fit_delay=opt.fit_delay,
        skip=skip,
        refine=opt.refine,
    )
    if opt.order == 2 and opt.zeros == 0 and not opt.fit_delay:
        ctl_fit = fit
    else:
        ctl_fit = fit_model(
            frf,
            good,
            weights,
            record,
            latency=latency,
            order=2,
            zeros=0,
            fit_delay=False,
            skip=skip,
            refine=opt.refine,
        )
        notes.append('controller model: a second-order fit made alongside (k/(s^2 + b1 s + b0))')
    feedback = design_feedback(ctl_fit.refined.nominal(), opt.target_damping)
    if feedback.note:
        notes.append(f'differential feedback: {feedback.note}')
    return SysIdResult(
        dt=dt,
        n_samples=record.n_samples,
        skipped_samples=skip,
        axes=record.axes,
        closed_loop=record.closed_loop,
        latency_samples=latency,
        band_hz=(float(lo), float(hi)),
        fit_points=int(np.count_nonzero(good)),
        frf=frf,
        fit=fit,
        controller_fit=ctl_fit,
        feedback=feedback,
        options=opt,
        source=record.source,
        notes=tuple(notes),
    )
