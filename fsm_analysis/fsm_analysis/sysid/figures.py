"""Figures of an identification: Figure 2 (sweep vs fits), Figure 4 (differential feedback).

- `bode_figure`: measured response (blue, the paper's sweep), frequency-domain fit (green, the
  paper's first fit), time-domain refined model (red, the paper's corrected model) and, for a
  simulated sweep, the true plant (black dashed); magnitude in dB of mrad/V, phase, coherence.
  Responses are the exact discrete ones with the known latency removed (e^{+j w L T}).
- `feedback_figure`: the refined model before and after the differential feedback compensation
  alpha (paper eq. 2), continuous time, like Figure 4.
- `time_figure`: the recorded angle against both models' simulated responses (a window), and
  their 1 V step responses (the paper's step-matching view).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from fsm_analysis.sysid.data import IdentifiedModel, SweepRecord, SysIdResult
from fsm_analysis.sysid.discrete import discrete_response, simulate_output, step_response
from fsm_analysis.sysid.feedback import compensated_response

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

SWEEP = '#1f77b4'
FIRST_FIT = '#2ca02c'
REFINED = '#d62728'
TRUE = 'black'


def _db(h: ComplexArray) -> FloatArray:
    out: FloatArray = 20.0 * np.log10(np.maximum(np.abs(h), 1e-300))
    return out


def _phase(h: ComplexArray) -> FloatArray:
    out: FloatArray = np.degrees(np.unwrap(np.angle(h)))
    return out


def bode_figure(result: SysIdResult, path: Path, *, truth: IdentifiedModel | None = None) -> Path:
    """Measured vs fitted Bode plot with coherence (like the paper's Figure 2)."""
    frf = result.frf
    lo, hi = result.band_hz
    show = (frf.f_hz >= lo) & (frf.f_hz <= hi)
    f = frf.f_hz[show]
    dt, lat = result.dt, result.latency_samples
    unit = result.model.unit_rad
    undo = np.exp(2j * math.pi * f * lat * dt)
    measured = frf.response[show] * undo / unit
    curves: list[tuple[str, ComplexArray, str, str]] = [
        (
            'frequency-domain fit',
            discrete_response(result.fit.frequency_fit, f, dt, lat),
            FIRST_FIT,
            '-',
        ),
        ('after time-domain refinement', discrete_response(result.model, f, dt, lat), REFINED, '-'),
    ]
    if truth is not None:
        curves.append(('true plant', discrete_response(truth, f, dt, lat), TRUE, '--'))
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, height_ratios=(3, 2, 1.2))
    ax_m, ax_p, ax_c = axes
    ax_m.semilogx(f, _db(measured), color=SWEEP, lw=1.0, label='sweep (measured)')
    ax_p.semilogx(f, _phase(measured), color=SWEEP, lw=1.0)
    for label, h, color, style in curves:
        hm = h * undo / unit
        ax_m.semilogx(f, _db(hm), color=color, ls=style, lw=1.2, label=label)
        ax_p.semilogx(f, _phase(hm), color=color, ls=style, lw=1.2)
    ax_m.set_ylabel('magnitude [dB mrad/V]')
    ax_p.set_ylabel('phase [deg]')
    for i, name in enumerate(frf.axes):
        ax_c.semilogx(f, frf.per_axis_coherence[show, i], lw=0.7, label=name)
    ax_c.semilogx(f, frf.coherence[show], color='k', lw=0.9, label='joint')
    ax_c.axhline(result.options.min_coherence, color='grey', ls=':', lw=0.8)
    ax_c.set_ylim(0, 1.05)
    ax_c.set_ylabel('coherence')
    ax_c.set_xlabel('frequency [Hz]')
    for ax in axes:
        ax.grid(which='both', alpha=0.3)
    ax_m.legend(fontsize=8)
    ax_c.legend(fontsize=7, ncol=3, loc='lower left')
    m = result.model
    ax_m.set_title(
        f'Swept frequency and fit (Figure 2): {_tf_text(m)}\n'
        f'{result.frf.estimator}; latency {lat} samples removed',
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _tf_text(m: IdentifiedModel) -> str:
    def poly(c: tuple[float, ...]) -> str:
        n = len(c) - 1
        terms = []
        for i, v in enumerate(c):
            p = n - i
            s = f'{v:.4g}' if not (v == 1.0 and p > 0) else ''
            terms.append(f'{s}{"s" if p >= 1 else ""}{f"^{p}" if p > 1 else ""}')
        return ' + '.join(terms)

    text = f'{poly(m.num)} / ({poly(m.den)})'
    if m.delay_s:
        text += f' e^(-{m.delay_s * 1e3:.3g} ms s)'
    return text


def feedback_figure(result: SysIdResult, path: Path) -> Path:
    """Model before and after the differential feedback compensation (like Figure 4)."""
    fb = result.feedback
    m = result.controller_fit.refined
    lo, hi = result.band_hz
    f = np.logspace(math.log10(max(lo, 0.1)), math.log10(hi), 600)
    before = m.response(f)
    after = compensated_response(m, fb.alpha, f)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax_m.semilogx(f, _db(before), color=SWEEP, label=f'before (damping {fb.damping_before:.3f})')
    ax_m.semilogx(
        f,
        _db(after),
        color=REFINED,
        label=f'after, alpha = {fb.alpha:.4g} V/(rad/s) (damping {fb.damping_after:.3f})',
    )
    ax_p.semilogx(f, _phase(before), color=SWEEP)
    ax_p.semilogx(f, _phase(after), color=REFINED)
    ax_m.set_ylabel('magnitude [dB mrad/V]')
    ax_p.set_ylabel('phase [deg]')
    ax_p.set_xlabel('frequency [Hz]')
    for ax in (ax_m, ax_p):
        ax.grid(which='both', alpha=0.3)
    ax_m.legend(fontsize=8)
    title = f'Differential feedback compensation (Figure 4): target damping {fb.target_damping:g}'
    if fb.note:
        title += f'\n{fb.note}'
    ax_m.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def time_figure(
    result: SysIdResult,
    record: SweepRecord,
    path: Path,
    *,
    truth: IdentifiedModel | None = None,
    window_s: float = 0.2,
) -> Path:
    """Recorded angle vs simulated responses of both fits, and the models' step responses."""
    dt, lat = result.dt, result.latency_samples
    keep = [record.axes.index(a) for a in result.axes if a in record.axes] or [0]
    u = record.command[:, keep]
    y = record.measured[:, keep] - record.measured[:, keep].mean(axis=0)
    y_first = simulate_output(result.fit.frequency_fit, u, dt, lat)
    y_ref = simulate_output(result.model, u, dt, lat)
    k0 = min(result.skipped_samples + round(0.5 / dt), max(0, len(y) - 2))
    n = max(2, min(round(window_s / dt), len(y) - k0))
    t = (k0 + np.arange(n)) * dt
    unit = result.model.unit_rad
    fig, (ax_t, ax_s) = plt.subplots(2, 1, figsize=(8, 7))
    ax_t.plot(t, y[k0 : k0 + n, 0] / unit, color=SWEEP, lw=1.2, label='measured')
    ax_t.plot(
        t,
        y_first[k0 : k0 + n, 0] / unit,
        color=FIRST_FIT,
        lw=0.9,
        label=f'frequency-domain fit ({result.fit.time_error_before:.3g} % error)',
    )
    ax_t.plot(
        t,
        y_ref[k0 : k0 + n, 0] / unit,
        color=REFINED,
        lw=0.9,
        ls='--',
        label=f'refined ({result.fit.time_error_after:.3g} % error)',
    )
    ax_t.set_xlabel('time [s]')
    ax_t.set_ylabel(f'{result.axes[0]} angle [mrad]')
    ax_t.set_title('Recorded angle vs the models driven by the recorded command', fontsize=9)
    ax_t.legend(fontsize=8)
    for label, model, color, style in (
        ('frequency-domain fit', result.fit.frequency_fit, FIRST_FIT, '-'),
        ('refined', result.model, REFINED, '--'),
        *((('true plant', truth, TRUE, ':'),) if truth is not None else ()),
    ):
        ts, ys = step_response(model, dt, lat)
        ax_s.plot(ts * 1e3, ys, color=color, ls=style, label=label)
    ax_s.set_xlabel('time [ms]')
    ax_s.set_ylabel('step response [mrad per V]')
    ax_s.set_title('Step responses (the paper corrects its model by matching these)', fontsize=9)
    ax_s.legend(fontsize=8)
    for ax in (ax_t, ax_s):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_figures(
    result: SysIdResult,
    record: SweepRecord,
    out: Path,
    *,
    truth: IdentifiedModel | None = None,
) -> dict[str, str]:
    """All three figures into `out`; returns name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    return {
        'figure2': str(bode_figure(result, out / 'fig02_sweep_fit.png', truth=truth)),
        'figure4': str(feedback_figure(result, out / 'fig04_differential_feedback.png')),
        'time': str(time_figure(result, record, out / 'time_step_fit.png', truth=truth)),
    }
