"""What the analysis of a recorded run writes: the JSON document, text tables, figures."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fsm_analysis.bag_analysis.results import URAD, BagAnalysis, CaseResult
from fsm_analysis.report import markdown_tables, result_json
from fsm_analysis.segments import (
    STATIC,
)


def result_document(result: BagAnalysis, files: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The JSON document: fsm-experiment's `tables/paper/ratios` plus the bag's segments."""
    origin = result.origin_ns
    pooled: dict[str, dict[str, list[int]]] = {c.condition: {} for c in result.cases}
    spectra: dict[str, dict[str, Any]] = {c.condition: {} for c in result.cases}
    for c in result.cases:
        pooled[c.condition][c.mode] = list(c.segments)
        spectra[c.condition][c.mode] = {
            'peaks_hz': c.peaks(3),
            'cumulative_rms_urad': c.cumulative_rms_top,
            'time_rms_urad': c.time_rms,
            'samples': c.n_samples,
            'per_axis': {
                axis: m.as_dict() for axis, m in zip(('tip', 'tilt'), c.per_axis, strict=True)
            },
        }
    return result_json(
        result.tables(),
        extra={
            'source': 'fsm-analyze',
            'bag': result.path,
            'namespace': result.options.namespace,
            'settle_s': result.options.settle_s,
            'dt': result.dt,
            'samples': result.n_samples,
            'duration_s': result.duration_s,
            'mode_source': result.mode_source,
            'condition_source': result.condition_source,
            'segments': [s.as_dict(origin) for s in result.segments],
            'pooled': pooled,
            'pooled_notes': result.pooled_notes(),
            'spectra': spectra,
            'notes': list(result.notes),
            'topics': dict(result.topic_counts),
            'files': dict(files or {}),
        },
    )


def text_segments(result: BagAnalysis) -> str:
    """The segment list for the terminal."""
    origin = result.origin_ns
    lines = [
        f'{result.path}: {result.n_samples} samples at {1 / result.dt:g} Hz '
        f'({result.duration_s:.3f} s); mode from {result.mode_source}, condition from '
        f'{result.condition_source}; {result.options.settle_s:g} s settling discarded after '
        'the start and each switch',
        f'  {"#":>3s} {"condition":10s} {"mode":8s} {"from [s]":>9s} {"settled":>9s} {"to [s]":>9s} {"analyzed":>9s}',
    ]
    for s in result.segments:
        d = s.as_dict(origin)
        tail = f'  excluded: {s.excluded}' if s.excluded else ''
        lines.append(
            f'  {s.index:3d} {s.condition:10s} {s.mode:8s} {d["start_s"]:9.3f} '
            f'{d["settled_s"]:9.3f} {d["end_s"]:9.3f} {s.n_analyzed:9d}{tail}'
        )
    for note in [*result.pooled_notes(), *result.notes]:
        lines.append(f'  note: {note}')
    return '\n'.join(lines)


def text_cases(result: BagAnalysis) -> str:
    """Per cell: samples, Parseval check and spectral peaks."""
    lines = ['Spectra (measured error):']
    for c in result.cases:
        peaks = ', '.join(f'{p:.1f}' for p in c.peaks(3))
        lines.append(
            f'  {c.condition:9s} {c.mode:6s} {c.n_samples:8d} samples  RMS {c.time_rms:9.3f} urad, '
            f'cumulative RMS at {c.spectrum.f_cum_hz[-1]:g} Hz {c.cumulative_rms_top:9.3f} urad; '
            f'ASD peaks {peaks} Hz'
        )
    return '\n'.join(lines)


def write_outputs(result: BagAnalysis, out: Path, *, plots: bool = True) -> dict[str, str]:
    """Figures (PNG) and report.md into `out`; returns name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    if plots:
        files.update(_figures(result, out))
    origin = result.origin_ns
    opts = result.options
    lines = [
        f'# Analysis of `{result.path}`',
        '',
        f'{result.n_samples} measured samples at {1 / result.dt:g} Hz ({result.duration_s:.3f} s). '
        f'Error = reference - measured (what the sensor sees), MAX / MEAN (of |e|) / RMS per '
        f'axis averaged over tip and tilt, as fsm-experiment. Mode from `{result.mode_source}`, '
        f'condition from `{result.condition_source}`; {opts.settle_s:g} s discarded after the '
        'start of the recording and after every switch.',
        '',
        '## Segments',
        '',
        '| # | condition | mode | from [s] | settled [s] | to [s] | analyzed samples | note |',
        '|---:|---|---|---:|---:|---:|---:|---|',
    ]
    for s in result.segments:
        d = s.as_dict(origin)
        lines.append(
            f'| {s.index} | {s.condition} | {s.mode} | {d["start_s"]:.3f} | {d["settled_s"]:.3f} | '
            f'{d["end_s"]:.3f} | {s.n_analyzed} | {s.excluded or ""} |'
        )
    lines += ['', '## Tables (urad, this bag | paper)', '', markdown_tables(result.tables())]
    pooled = result.pooled_notes()
    if pooled or result.notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in [*pooled, *result.notes]] + ['']
    lines += [
        '## Per cell',
        '',
        '| condition | mode | segments | samples | RMS tip | RMS tilt | RMS (quadratic mean) | cumulative RMS at f_max | ASD peaks [Hz] |',
        '|---|---|---|---:|---:|---:|---:|---:|---|',
    ]
    for c in result.cases:
        peaks = ', '.join(f'{p:.1f}' for p in c.peaks(3))
        seg_ids = ', '.join(str(i) for i in c.segments)
        lines.append(
            f'| {c.condition} | {c.mode} | {seg_ids} | {c.n_samples} | {c.per_axis[0].rms:.3f} | '
            f'{c.per_axis[1].rms:.3f} | {c.time_rms:.3f} | {c.cumulative_rms_top:.3f} | {peaks} |'
        )
    if files:
        lines += ['', '## Figures', ''] + [f'- {k}: `{Path(v).name}`' for k, v in files.items()]
    report = out / 'report.md'
    report.write_text('\n'.join(lines) + '\n')
    files['report'] = str(report)
    return files


def _figures(result: BagAnalysis, out: Path) -> dict[str, str]:
    from fsm_analysis import plots as pl

    files: dict[str, str] = {'overview': str(overview_figure(result, out / 'overview.png'))}
    by: dict[str, dict[str, CaseResult]] = {}
    for c in result.cases:
        by.setdefault(c.condition, {})[c.mode] = c
    for cond, cases in by.items():
        files[f'{cond}_time'] = str(
            pl.time_figure(
                {m: c.records[0] for m, c in cases.items()},
                result.dt,
                out / f'{cond}_time.png',
                title=f'{cond.capitalize()}: measured error (tip), first second after settling',
            )
        )
        files[f'{cond}_asd'] = str(
            pl.asd_figure(
                {m: c.spectrum for m, c in cases.items()},
                out / f'{cond}_asd.png',
                title=f'{cond.capitalize()}: error spectrum (Welch ASD, both axes)',
            )
        )
    panels = [
        (cond.capitalize(), {m: c.spectrum for m, c in cases.items()}) for cond, cases in by.items()
    ]
    files['cumulative_rms'] = str(pl.cumulative_figure(panels, out / 'cumulative_rms.png'))
    return files


def overview_figure(result: BagAnalysis, path: Path) -> Path:
    """The whole run: error per axis over time, segments shaded, settling spans hatched."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from fsm_analysis.plots import COLORS

    t = (result.stamps_ns - result.origin_ns) * 1e-9
    step = max(1, result.n_samples // 20000)  # plot at most ~20k points per axis
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for ax, axis, name in zip(axes, (0, 1), ('tip', 'tilt'), strict=True):
        ax.plot(t[::step], result.error[::step, axis] * URAD, lw=0.5, color='k')
        for s in result.segments:
            a = (s.start_ns - result.origin_ns) * 1e-9
            f = (s.first_ns - result.origin_ns) * 1e-9
            b = (s.stop_ns - result.origin_ns) * 1e-9
            color = COLORS.get(s.mode, '#888888')
            ax.axvspan(a, b, color=color, alpha=0.12 if s.condition == STATIC else 0.25, lw=0)
            ax.axvspan(a, f, facecolor='none', hatch='//', edgecolor='#999999', lw=0)
        ax.set_ylabel(f'{name} error [urad]')
        ax.grid(alpha=0.3)
    for s in result.segments:
        mid = ((s.start_ns + s.stop_ns) / 2 - result.origin_ns) * 1e-9
        axes[0].annotate(
            f'{s.mode}/{s.condition[:3]}',
            (mid, 1.0),
            xycoords=('data', 'axes fraction'),
            ha='center',
            va='bottom',
            fontsize=8,
        )
    axes[-1].set_xlabel('time from the first sample [s]')
    fig.suptitle(f'{Path(result.path).name}: segments (shaded by mode, hatched: settling)', y=0.995)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
