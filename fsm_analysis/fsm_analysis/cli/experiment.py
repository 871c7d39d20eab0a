"""`fsm-experiment`: the paper's experiment (and any scenario) through the offline engine.

fsm-experiment paper [--seeds N] [--duration S] [--out DIR] [--json PATH]
fsm-experiment run SCENARIO [SCENARIO ...] [--modes pid,dob,arc] ...
fsm-experiment run feedforward [--cases ...] [--feedforward none,fixed,adaptive] ...
fsm-experiment list
fsm-experiment calibrate      # recompute the two calibrated knobs of paper-vibration
fsm-experiment design         # recompute the gains from the design rules
fsm-experiment montecarlo --variants N [--seeds S] [--uncertainty SCENARIO|FILE] [--duration S]
                          [--chunk LANES] [--cluster ADDRESS|local:N] [--json PATH] [--figure PATH]
fsm-experiment paper-fit [--starts N] [--seed S] [--ms-max MS] [--json PATH]   # what Tables 2-3 imply
fsm-experiment tune --mode MODE [--ms 2] [--gm DB] [--pm DEG] [--uncertainty ...] --out params.yaml
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fsm_analysis import paper
from fsm_analysis.cli import paper_fit_cmd, tune_cmd
from fsm_analysis.errors import AnalysisError
from fsm_analysis.experiment import ExperimentResult, run_experiment
from fsm_analysis.replication import Finding, findings
from fsm_analysis.report import (
    markdown_findings,
    markdown_tables,
    result_json,
    text_findings,
    text_tables,
)
from fsm_analysis.scenario import list_scenarios, load_scenario
from fsm_msgs_py.commandline import Parser, UsageError, integer, positive


def _out_dir(arg: str | None, tag: str) -> Path:
    if arg:
        return Path(arg)
    stamp = datetime.now(UTC).strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{stamp}-{tag}'


def write_outputs(
    result: ExperimentResult, found: list[Finding], out: Path, *, plots: bool, title: str
) -> dict[str, str]:
    """Figures and the Markdown report into `out`; returns name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    if plots:
        from fsm_analysis import plots as pl

        by: dict[str, dict[str, Any]] = {}
        for c in result.cases:
            by.setdefault(c.condition, {})[c.mode] = c
        if 'static' in by:
            files['figure9'] = str(
                pl.time_figure(
                    {m: c.example for m, c in by['static'].items()},
                    result.cases[0].dt,
                    out / 'fig09_static_time.png',
                    title='Static error (Figure 9)',
                )
            )
            files['static_asd'] = str(
                pl.asd_figure(
                    {m: c.spectrum for m, c in by['static'].items()},
                    out / 'static_asd.png',
                    title='Static error spectrum (noise through the loop)',
                )
            )
        if 'vibration' in by:
            files['figure10'] = str(
                pl.time_figure(
                    {m: c.example for m, c in by['vibration'].items()},
                    result.cases[0].dt,
                    out / 'fig10_vibration_time.png',
                    title='Error under vibration (Figure 10)',
                )
            )
            files['figure11'] = str(
                pl.asd_figure(
                    {m: c.spectrum for m, c in by['vibration'].items()},
                    out / 'fig11_vibration_asd.png',
                    title='Error spectrum under vibration (Figure 11)',
                )
            )
        panels = [
            (cond.capitalize(), {m: c.spectrum for m, c in rows.items()})
            for cond, rows in by.items()
        ]
        files['cumulative_rms'] = str(pl.cumulative_figure(panels, out / 'cumulative_rms.png'))
    tables = result.tables()
    lines = [
        f'# {title}',
        '',
        f'Seeds {list(result.seeds)}, {result.duration_s:g} s per run ({result.settle_s:g} s settling '
        'discarded), metrics averaged over seeds and both axes; errors are what the sensor measures.',
        '',
        markdown_tables(tables),
        '## Replication checks',
        '',
        markdown_findings(found),
        '## Per case',
        '',
        '| condition | mode | RMS model | RMS predicted (freq. domain) | true-angle RMS | command RMS [V] | saturated | spectral peaks [Hz] |',
        '|---|---|---:|---:|---:|---:|---:|---|',
    ]
    for c in result.cases:
        peaks = ', '.join(f'{p:.0f}' for p in c.spectrum.peaks(3))
        lines.append(
            f'| {c.condition} | {c.mode} | {c.metrics.rms:.3f} | {c.predicted_rms:.3f} | '
            f'{c.true_metrics.rms:.3f} | {c.command_rms:.4f} | {100 * c.saturated_fraction:.2f} % | {peaks} |'
        )
    if files:
        lines += ['', '## Figures', ''] + [f'- {k}: `{Path(v).name}`' for k, v in files.items()]
    lines += ['', '## Scenarios', ''] + [
        f'- `{sc.name}`: {sc.description} ({sc.path})' for sc in result.scenarios
    ]
    report = out / 'report.md'
    report.write_text('\n'.join(lines) + '\n')
    files['report'] = str(report)
    return files


def _run(args: argparse.Namespace, names: Sequence[str], tag: str, title: str) -> int:
    scenarios = [load_scenario(n) for n in names]
    seeds = list(range(args.seeds)) if args.seeds else None
    modes = [m.strip() for m in args.modes.split(',') if m.strip()]
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f'  [{time.perf_counter() - t0:6.1f} s] {msg}', file=sys.stderr, flush=True)

    n_seeds = args.seeds or len(scenarios[0].seeds)
    dur = args.duration or scenarios[0].duration_s
    print(
        f'Running {", ".join(names)} x {", ".join(modes)}: {n_seeds} seeds, {dur:g} s at '
        f'{1 / scenarios[0].dt:g} Hz, 2 axes',
        file=sys.stderr,
    )
    result = run_experiment(
        scenarios,
        modes=modes,
        seeds=seeds,
        duration_s=args.duration,
        jobs=args.jobs,
        progress=progress,
    )
    sim_s = time.perf_counter() - t0
    paper_layout = result.by_condition and set(modes) >= set(paper.MODES)
    found = findings(result, diagnose=not args.no_diagnose) if paper_layout else []
    out = _out_dir(args.out, tag)
    files = write_outputs(result, found, out, plots=not args.no_plots, title=title)
    print(text_tables(result.tables()))
    if found:
        print(text_findings(found))
    print(
        f'\nReport and figures: {out}/  (simulation {sim_s:.1f} s, total {time.perf_counter() - t0:.1f} s)'
    )
    if args.json:
        doc = result_json(
            result.tables(),
            found=found,
            extra={
                'scenarios': [sc.name for sc in result.scenarios],
                'seeds': list(result.seeds),
                'duration_s': result.duration_s,
                'settle_s': result.settle_s,
                'predicted_rms': {c.condition: {} for c in result.cases}
                | {
                    cond: {c.mode: c.predicted_rms for c in result.cases if c.condition == cond}
                    for cond in {c.condition for c in result.cases}
                },
                'files': files,
                'wall_time_s': time.perf_counter() - t0,
            },
        )
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0


def _feedforward(args: argparse.Namespace) -> int:
    """`run feedforward`: every feedback mode without and with feedforward, beside bounds."""
    from fsm_analysis import ff_study

    cases = ff_study.study_cases(
        [c.strip() for c in args.cases.split(',') if c.strip()] if args.cases else None
    )
    modes = [m.strip() for m in args.modes.split(',') if m.strip()]
    ffs = [f.strip() for f in args.feedforward.split(',') if f.strip()]
    designs = [d.strip() for d in args.designs.split(',') if d.strip()]
    seeds = list(range(args.seeds)) if args.seeds else [0, 1, 2]
    duration = args.duration or 10.0
    settle = min(ff_study.STUDY_SETTLE_S, 0.3 * duration)
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f'  [{time.perf_counter() - t0:6.1f} s] {msg}', file=sys.stderr, flush=True)

    print(
        f'Running the feedforward study: {len(cases)} cases x {", ".join(modes)} x '
        f'{", ".join(ffs)}, {len(seeds)} seeds, {duration:g} s',
        file=sys.stderr,
    )
    study = ff_study.run_study(
        cases,
        modes=modes,
        feedforwards=ffs,
        designs=designs,
        seeds=seeds,
        duration_s=duration,
        settle_s=settle,
        jobs=args.jobs,
        progress=progress,
    )
    text = ff_study.report(study)
    print(text)
    out = _out_dir(args.out, 'feedforward')
    out.mkdir(parents=True, exist_ok=True)
    (out / 'feedforward.txt').write_text(text + '\n')
    files = {'report': str(out / 'feedforward.txt')}
    if not args.no_plots:
        from fsm_analysis import plots as pl

        for case in study.cases:
            panels: dict[str, dict[str, Any]] = {}
            for r in study.results:
                if r.scenario == case.name:
                    key = r.feedforward if not r.design else f'{r.feedforward} ({r.design})'
                    panels.setdefault(r.mode, {})[key] = r.spectrum
            if panels:
                name = f'asd_{case.name}'.replace('%', 'pct').replace('+', 'plus')
                files[name] = str(
                    pl.feedforward_asd_figure(
                        panels,
                        out / f'{name}.png',
                        title=f'{case.name}: error ASD without and with feedforward',
                    )
                )
    print(f'\nReport and figures: {out}/  (total {time.perf_counter() - t0:.1f} s)')
    if args.json:
        doc = {
            'results': ff_study.results_json(study),
            'seeds': list(study.seeds),
            'duration_s': study.duration_s,
            'settle_s': study.settle_s,
            'bound_taps': ff_study.BOUND_TAPS,
            'cases': [
                {
                    'name': c.name,
                    'description': c.scenario.description,
                    'note': c.note,
                    'coherence': c.coherence,
                }
                for c in study.cases
            ],
            'files': files,
            'wall_time_s': time.perf_counter() - t0,
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0


def _calibrate() -> int:
    from fsm_analysis.prediction import calibrate

    sc = load_scenario('paper-vibration')
    cal = calibrate(
        sc,
        static_rms=paper.TABLES['static']['pid']['rms'] * 1e-6,
        vibration_rms=paper.TABLES['vibration']['pid']['rms'] * 1e-6,
    )
    print(
        f'sensor.noise_rms = {cal.noise_rms:.5g} rad   (PID static RMS {cal.static_target_rms * 1e6:.4f} urad)'
    )
    print(
        f'coupling         = {cal.coupling:.5g} V/(m/s^2)   (PID vibration RMS {cal.vibration_target_rms * 1e6:.4f} urad)'
    )
    print(
        f'scenario has       {sc.plant.sensor.noise_rms:.5g} rad and {sc.plant.coupling[0]:.5g} V/(m/s^2)'
    )
    return 0


def _design() -> int:
    import dataclasses

    from fsm_analysis.prediction import plant_ss
    from fsm_control import tuning

    sc = load_scenario('paper-vibration')
    loop = sc.controller.loop
    plant = plant_ss(sc.plant, sc.dt)
    pid = tuning.migo_pid(loop, plant)
    loop = dataclasses.replace(loop, pid=pid)
    dob = tuning.design_dob(loop, plant)
    arc = tuning.design_arc(loop, plant)
    print(
        f'pid.p = {pid.p:.4g}  pid.i = {pid.i:.4g}  pid.d = {pid.d:.4g}   (MIGO, Ms <= {tuning.PID_MS})'
    )
    print(f'dob.q_cutoff_hz = {dob.value:.4g}   (first crossing of Ms = {tuning.ADDON_MS})')
    print(
        f'arc.k = {arc.value:.4g}  arc.gamma = {arc.config.gamma:.4g}   (first crossing of Ms = {tuning.ADDON_MS}, Gamma = K^2/(4 Jn))'
    )
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    from fsm_analysis.sensitivity import study

    rows = study(progress=lambda m: print(f'  {m}', file=sys.stderr, flush=True))
    print('Predicted RMS [urad] when the design rules change (PID always MIGO at Ms <= 1.4;')
    print('noise and coupling re-calibrated to the two PID figures each time):')
    print(
        f'{"latency":>8s} {"add-on Ms":>9s} {"Q cutoff":>9s} {"ARC K":>7s} {"DOB vib":>8s} {"ARC vib":>8s} '
        f'{"PID/ARC":>8s} {"DOB/ARC":>8s} {"DOB st.":>8s} {"ARC st.":>8s}'
    )
    for r in rows:
        print(
            f'{r.latency_samples:8d} {r.addon_ms:9.2g} {r.q_cutoff_hz:9.1f} {r.arc_k:7.3f} {r.vibration["dob"]:8.2f} '
            f'{r.vibration["arc"]:8.2f} {r.pid_over_arc:8.2f} {r.dob_over_arc:8.2f} {r.static["dob"]:8.3f} {r.static["arc"]:8.3f}'
        )
    print(
        f'paper: PID/ARC {paper.CLAIMED_PID_OVER_ARC}, DOB/ARC {paper.CLAIMED_DOB_OVER_ARC} (abstract), '
        f'static DOB {paper.TABLES["static"]["dob"]["rms"]}, static ARC {paper.TABLES["static"]["arc"]["rms"]}'
    )
    if args.json:
        doc = [
            dataclasses.asdict(r) | {'pid_over_arc': r.pid_over_arc, 'dob_over_arc': r.dob_over_arc}
            for r in rows
        ]
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0


class _ProgressLine:
    """`lanes done / total, elapsed, ETA` on stderr (one rewritten line on a terminal)."""

    def __init__(self, *, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int) -> None:
        if self.quiet:
            return
        elapsed = time.perf_counter() - self.t0
        eta = f'{elapsed * (total - done) / done:.0f} s' if done else '?'
        end = '\r' if self.tty and done < total else '\n'
        print(
            f'  {done}/{total} lanes ({100 * done / total:5.1f} %), {elapsed:.0f} s, ETA {eta}   ',
            end=end,
            file=sys.stderr,
            flush=True,
        )


def _montecarlo(args: argparse.Namespace) -> int:
    from fsm_analysis import montecarlo as mc
    from fsm_analysis.cluster import open_backend, parse_cluster

    if args.seeds < 0:
        print(f'fsm-experiment: --seeds must be >= 0, got {args.seeds}', file=sys.stderr)
        return 2
    spec = parse_cluster(args.cluster) if args.cluster else None
    unc = mc.load_uncertainty(args.uncertainty)
    sc = mc.base_scenario(args.duration)
    settings = mc.Settings(
        variants=args.variants,
        seeds=tuple(range(args.seeds)) if args.seeds else sc.seeds,
        duration_s=args.duration,
        modes=tuple(m.strip() for m in args.modes.split(',') if m.strip()),
        chunk=args.chunk if args.chunk is not None else mc.DEFAULT_CHUNK,
        sample_seed=args.sample_seed,
        margins=not args.no_margins,
    )
    if not args.quiet:
        print(
            f'Monte Carlo: {settings.variants} variants x {len(settings.seeds)} seeds x '
            f'{", ".join(settings.modes)}, {sc.duration_s:g} s at {1 / sc.dt:g} Hz, chunks of '
            f'{settings.chunk} lanes, {spec or "in-process"}',
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    with open_backend(spec) as backend:
        result = mc.run_montecarlo(
            settings,
            uncertainty=unc,
            scenario=sc,
            backend=backend,
            progress=_ProgressLine(quiet=args.quiet),
        )
    wall = time.perf_counter() - t0
    print(mc.text_report(result))
    print(f'\n{result.lane_steps:.3g} lane-steps in {wall:.1f} s')
    if args.figure:
        from fsm_analysis import plots as pl

        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        pl.rms_distribution_figure(
            {m.mode: m.rms for m in result.modes},
            Path(args.figure),
            title=f'Error RMS over {settings.variants} plant variants ({unc.name})',
        )
    if args.json:
        doc = result.as_json() | {'wall_time_s': wall}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface."""
    parser = Parser(prog='fsm-experiment', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            '--seeds', type=integer(0), default=0, help="number of seeds (default: the scenario's)"
        )
        p.add_argument('--duration', type=positive, default=None, help='seconds per run')
        p.add_argument('--modes', default=','.join(paper.MODES), help='comma-separated modes')
        p.add_argument('--out', default=None, help='output folder (default runs/<timestamp>-...)')
        p.add_argument('--json', default=None, help='write the results as JSON')
        p.add_argument(
            '--jobs', type=integer(1), default=None, help='parallel processes (default: cores)'
        )
        p.add_argument('--no-plots', action='store_true', help='skip the figures')
        p.add_argument(
            '--no-diagnose', action='store_true', help='skip the diagnostics of unreached figures'
        )

    common(sub.add_parser('paper', help='static and vibration for pid, dob, arc (Tables 2 and 3)'))
    run = sub.add_parser('run', help='any scenarios (names or files)')
    run.add_argument('scenarios', nargs='+', help="scenario names or files, or 'feedforward'")
    common(run)
    run.add_argument(
        '--cases', default=None, help='feedforward study: comma-separated cases (default all)'
    )
    run.add_argument(
        '--feedforward',
        default='none,fixed,adaptive',
        help='feedforward study: comma-separated feedforward modes',
    )
    run.add_argument(
        '--designs',
        default='model,identified',
        help='feedforward study: model (nominal, known latencies), identified (fsm-sysid)',
    )
    sub.add_parser('list', help='bundled scenarios')
    sub.add_parser('calibrate', help='recompute the calibrated noise and coupling')
    sub.add_parser('design', help='recompute the gains from the design rules')
    sens = sub.add_parser(
        'sensitivity', help='predicted comparison for other latencies and robustness bounds'
    )
    sens.add_argument('--json', default=None)
    mcp = sub.add_parser(
        'montecarlo', help='every mode on N sampled plants: stable fraction, RMS spread, Ms'
    )
    mcp.add_argument('--variants', type=int, required=True, help='number of sampled plants')
    mcp.add_argument(
        '--seeds',
        type=int,
        default=0,
        help="noise/vibration seeds per variant (default: the scenario's)",
    )
    mcp.add_argument(
        '--uncertainty',
        default='model-error',
        help='bundled scenario (its errors as ranges) or an uncertainty YAML file',
    )
    mcp.add_argument('--duration', type=float, default=2.0, help='seconds per run (default 2)')
    mcp.add_argument('--modes', default=','.join(paper.MODES), help='comma-separated modes')
    mcp.add_argument('--chunk', type=int, default=None, help='lanes per task (default 2000)')
    mcp.add_argument(
        '--cluster', default=None, help='local:N (N local Dask workers) or a scheduler address'
    )
    mcp.add_argument('--sample-seed', type=int, default=0, help='seed of the variant draws')
    mcp.add_argument(
        '--no-margins', action='store_true', help='skip the linearized loops (eigenvalues, Ms)'
    )
    mcp.add_argument('--json', default=None, help='write the results as JSON')
    mcp.add_argument('--figure', default=None, help='write the RMS distribution as PNG')
    mcp.add_argument('--quiet', action='store_true', help='no progress on stderr')
    paper_fit_cmd.add_parser(sub)
    tune_cmd.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(f'fsm-experiment: error: {exc} (see fsm-experiment --help)', file=sys.stderr)
        return 2
    try:
        if args.command == 'paper':
            return _run(
                args,
                ['paper-static', 'paper-vibration'],
                'paper',
                'FSM anti-disturbance: PID vs PID+DOB vs PID+ARC (paper replication)',
            )
        if args.command == 'run' and args.scenarios == ['feedforward']:
            return _feedforward(args)
        if args.command == 'run':
            return _run(args, args.scenarios, 'run', f'Experiment: {", ".join(args.scenarios)}')
        if args.command == 'list':
            for name in list_scenarios():
                sc = load_scenario(name)
                print(f'{name:18s} {sc.condition:9s} {sc.description[:90]}')
            return 0
        if args.command == 'calibrate':
            return _calibrate()
        if args.command == 'sensitivity':
            return _sensitivity(args)
        if args.command == 'montecarlo':
            return _montecarlo(args)
        if args.command == 'paper-fit':
            return paper_fit_cmd.run(args)
        if args.command == 'tune':
            return tune_cmd.run(args)
        return _design()
    except AnalysisError as exc:
        print(f'fsm-experiment: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('fsm-experiment: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    raise SystemExit(main())
