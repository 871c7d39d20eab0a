"""Figures like the paper's Figures 9-11, plus the cumulative RMS (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from fsm_analysis.metrics import Spectrum
from fsm_analysis.report import label

COLORS = {'pid': '#1f77b4', 'dob': '#d62728', 'arc': '#2ca02c'}


def _label(mode: str) -> str:
    return label(mode)


def time_figure(
    series: Mapping[str, NDArray[np.float64]],
    dt: float,
    path: Path,
    *,
    title: str,
    window_s: float = 1.0,
) -> Path:
    """Error time series per mode (urad), one panel each, like Figures 9 and 10."""
    fig, axes = plt.subplots(
        len(series), 1, figsize=(8, 2.2 * len(series)), sharex=True, squeeze=False
    )
    n = int(window_s / dt)
    for ax, (mode, e) in zip(axes[:, 0], series.items(), strict=True):
        x = np.asarray(e[:n]) * 1e6
        ax.plot(np.arange(len(x)) * dt, x, lw=0.6, color=COLORS.get(mode))
        ax.set_ylabel(f'{_label(mode)}\nerror [urad]')
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def asd_figure(
    spectra: Mapping[str, Spectrum], path: Path, *, title: str, f_min: float = 1.0
) -> Path:
    """Amplitude spectral density of the error per mode, like Figure 11."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for mode, sp in spectra.items():
        m = sp.f_hz >= f_min
        ax.loglog(sp.f_hz[m], sp.asd[m] * 1e6, lw=0.9, color=COLORS.get(mode), label=_label(mode))
    ax.set_xlabel('frequency [Hz]')
    ax.set_ylabel('error ASD [urad/sqrt(Hz)]')
    ax.grid(which='both', alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def cumulative_figure(panels: Sequence[tuple[str, Mapping[str, Spectrum]]], path: Path) -> Path:
    """Cumulative RMS of the error over frequency, one panel per condition."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.2), squeeze=False)
    for ax, (title, spectra) in zip(axes[0], panels, strict=True):
        for mode, sp in spectra.items():
            f = sp.f_cum_hz
            m = f > 0
            ax.semilogx(
                f[m], sp.cumulative_rms[m] * 1e6, color=COLORS.get(mode), label=_label(mode)
            )
        ax.set_xlabel('frequency [Hz]')
        ax.set_ylabel('cumulative RMS [urad]')
        ax.set_title(title)
        ax.grid(which='both', alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


FF_STYLES = {'none': ('#7f7f7f', '-'), 'fixed': ('#ff7f0e', '--'), 'adaptive': ('#9467bd', '-')}


def feedforward_asd_figure(
    panels: Mapping[str, Mapping[str, Spectrum]], path: Path, *, title: str, f_min: float = 1.0
) -> Path:
    """Error ASD per feedback mode (one panel each), without and with feedforward (Figure 11
    style)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    for ax, (mode, spectra) in zip(axes[0], panels.items(), strict=True):
        for ff, sp in spectra.items():
            m = sp.f_hz >= f_min
            color, style = FF_STYLES.get(ff.split(' ')[0], ('#000000', ':'))
            if 'identified' in ff:
                style = ':'
            ax.loglog(sp.f_hz[m], sp.asd[m] * 1e6, lw=0.9, color=color, ls=style, label=ff)
        ax.set_title(f'{_label(mode)}')
        ax.set_xlabel('frequency [Hz]')
        ax.grid(which='both', alpha=0.3)
        ax.legend(title='feedforward')
    axes[0, 0].set_ylabel('error ASD [urad/sqrt(Hz)]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def rms_distribution_figure(
    rms_urad: Mapping[str, NDArray[np.float64]], path: Path, *, title: str
) -> Path:
    """Distribution of the error RMS over plant variants per mode: histogram and the
    empirical CDF with p50/p95/p99 marked (stable variants only)."""
    fig, (hist, cdf) = plt.subplots(1, 2, figsize=(11, 4.2))
    finite = [v[np.isfinite(v)] for v in rms_urad.values()]
    every = np.concatenate(finite) if finite else np.zeros(0)
    bins = np.linspace(every.min(), every.max(), 40) if every.size > 1 else 10
    for mode, ok in zip(rms_urad, finite, strict=True):
        if not ok.size:
            continue
        color = COLORS.get(mode)
        hist.hist(ok, bins=bins, color=color, alpha=0.45, label=_label(mode))
        x = np.sort(ok)
        cdf.step(
            x, np.arange(1, x.size + 1) / x.size, where='post', color=color, label=_label(mode)
        )
        for q in (50, 95, 99):
            cdf.axvline(float(np.percentile(ok, q)), color=color, ls=':', lw=0.8)
    hist.set_xlabel('error RMS [urad]')
    hist.set_ylabel('variants')
    cdf.set_xlabel('error RMS [urad]')
    cdf.set_ylabel('fraction of stable variants (dotted: p50, p95, p99)')
    for ax in (hist, cdf):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
