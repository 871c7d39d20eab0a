"""`fsm-sysid`: identify the mirror model from a sweep (paper section 2).

    fsm-sysid BAG [--namespace fsm] [--order 2] [--zeros 0] [--delay] [--out DIR] [--json PATH]
    fsm-sysid --simulate [--duration 10] [--signal white|chirp] [--amplitude 1] [--closed-loop]
              [--resonance HZ ZETA] [--plant-delay S] [--record BAG] [... the same options]

BAG is a bag recorded while the controller ran mode `excite` (fsm-launch --mode excite
--record DIR). `--simulate` runs the sweep on the plant simulator through the offline engine
instead (optionally recording it as a bag) and compares the result with the true plant.
Writes the ROS parameter file `model.yaml` (/<ns>/plant_sim and /<ns>/controller model.*),
`sysid.json` and the figures into --out. Errors are one line on stderr,
`fsm-sysid: error: ...`, with exit status 1 (2 for usage errors).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fsm_analysis.errors import AnalysisError, SysIdError
from fsm_bag.errors import BagError
from fsm_msgs_py.commandline import (
    EXIT_OK,
    Parser,
    UsageError,
    run_main,
)

PROG = 'fsm-sysid'


def _parser() -> Parser:
    p = Parser(
        prog=PROG,
        description='Identify the mirror model (V -> mrad) from a white-noise or chirp sweep.',
    )
    p.add_argument('bag', nargs='?', metavar='BAG', help='bag recorded in mode excite')
    p.add_argument('--namespace', default='fsm', help='namespace of the topics (default fsm)')
    p.add_argument(
        '--disturbance',
        action='store_true',
        help=(
            'identify the disturbance path (accelerometer -> disturbance) from a bag of a '
            'vibration run instead of the mirror; writes the fixed feedforward parameters'
        ),
    )
    g = p.add_argument_group('identification')
    g.add_argument('--order', type=int, default=2, help='denominator order (default 2)')
    g.add_argument('--zeros', type=int, default=0, help='numerator order (default 0)')
    g.add_argument('--delay', action='store_true', help='fit a pure delay beyond the latency')
    g.add_argument(
        '--latency-samples',
        type=int,
        default=None,
        help="known total latency in samples (default: 2, or the simulated plant's)",
    )
    g.add_argument('--nperseg', type=int, default=None, help='Welch segment length')
    g.add_argument(
        '--min-coherence', type=float, default=None, help='default 0.5 (0.8 with --disturbance)'
    )
    g.add_argument('--band', type=float, nargs=2, metavar=('LO', 'HI'), help='fit band [Hz]')
    g.add_argument('--skip', type=float, default=0.2, help='start left out [s] (default 0.2)')
    g.add_argument('--no-refine', action='store_true', help='skip the time-domain refinement')
    g.add_argument(
        '--linear-weighting', action='store_true', help='weight per Welch bin, not per decade'
    )
    g.add_argument(
        '--damping', type=float, default=0.7, help='target damping of the differential feedback'
    )
    o = p.add_argument_group('output')
    o.add_argument(
        '--out', type=Path, default=None, help='output folder (default runs/<stamp>-sysid)'
    )
    o.add_argument('--json', type=Path, default=None, help='also write the JSON summary here')
    o.add_argument('--no-plots', action='store_true', help='no figures')
    o.add_argument('--no-alpha', action='store_true', help='leave feedback.alpha out of model.yaml')
    s = p.add_argument_group('simulation (--simulate)')
    s.add_argument('--simulate', action='store_true', help='sweep the simulator instead of a bag')
    s.add_argument(
        '--scenario', default='paper-static', help='controller and plant (default paper-static)'
    )
    s.add_argument('--duration', type=float, default=10.0, help='sweep length [s] (default 10)')
    s.add_argument('--signal', choices=('white', 'chirp'), default=None, help='excitation')
    s.add_argument('--amplitude', type=float, default=None, help='excitation peak [V]')
    s.add_argument('--excite-band', type=float, nargs=2, metavar=('LO', 'HI'), help='[Hz]')
    s.add_argument('--period', type=float, default=None, help='excitation period [s]')
    s.add_argument('--closed-loop', action='store_true', help='excite on top of the PID loop')
    s.add_argument('--seed', type=int, default=0, help='excitation and noise seed')
    s.add_argument(
        '--resonance',
        type=float,
        nargs=2,
        action='append',
        metavar=('HZ', 'ZETA'),
        help='add a structural resonance to the true plant (repeatable)',
    )
    s.add_argument('--plant-delay', type=float, default=None, help='true plant delay [s]')
    s.add_argument('--noise', type=float, default=None, help='sensor noise RMS [rad]')
    s.add_argument('--record', type=Path, default=None, help='also write the sweep as a bag')
    return p


def _options(args: argparse.Namespace) -> Any:
    from fsm_analysis.sysid import SysIdOptions

    return SysIdOptions(
        order=args.order,
        zeros=args.zeros,
        fit_delay=args.delay,
        latency_samples=args.latency_samples,
        nperseg=args.nperseg,
        min_coherence=0.5 if args.min_coherence is None else args.min_coherence,
        f_min=args.band[0] if args.band else None,
        f_max=args.band[1] if args.band else None,
        skip_s=args.skip,
        refine=not args.no_refine,
        log_weighting=not args.linear_weighting,
        target_damping=args.damping,
    )


def _simulated(args: argparse.Namespace) -> tuple[Any, Any]:
    from fsm_analysis.scenario import load_scenario
    from fsm_analysis.sysid import simulate_sweep
    from fsm_control import ConfigError
    from fsm_plant_sim import PlantError
    from fsm_plant_sim.config import Resonance

    sc = load_scenario(args.scenario)
    try:
        ex = sc.controller.section('excite')
        changes: dict[str, Any] = {'seed': args.seed}
        if args.signal:
            changes['signal'] = args.signal
        if args.amplitude is not None:
            changes['amplitude'] = args.amplitude
        if args.excite_band:
            changes['f_lo'], changes['f_hi'] = args.excite_band
        if args.period is not None:
            changes['period_s'] = args.period
        if args.closed_loop:
            changes['closed_loop'] = True
        ex = replace(ex, **changes)
        plant = sc.plant
        if args.resonance:
            extra = tuple(Resonance(f_hz=f, zeta=z) for f, z in args.resonance)
            plant = replace(plant, resonances=(*plant.resonances, *extra))
        if args.plant_delay is not None:
            plant = replace(plant, model=replace(plant.model, delay_s=args.plant_delay))
        if args.noise is not None:
            plant = replace(plant, sensor=replace(plant.sensor, noise_rms=args.noise))
    except (ConfigError, PlantError) as exc:
        raise SysIdError(str(exc)) from exc
    if not (math.isfinite(args.duration) and args.duration > 0):
        msg = f'--duration must be > 0 s, got {args.duration}'
        raise SysIdError(msg)
    print(
        f'{PROG}: simulating a {args.duration:g} s {ex.signal} sweep '
        f'({"closed" if ex.closed_loop else "open"} loop, {ex.amplitude:g} V peak) '
        f'on scenario {sc.name}',
        file=sys.stderr,
    )
    return sc, simulate_sweep(
        controller=sc.controller, plant=plant, excite=ex, duration_s=args.duration, seed=args.seed
    )


def _poly(c: Sequence[float]) -> str:
    return '[' + ', '.join(f'{v:.6g}' for v in c) + ']'


def _report(result: Any, extra: dict[str, Any]) -> str:
    m = result.model
    f = result.fit
    lines = [
        f'source:     {result.source}',
        f'estimator:  {result.frf.estimator}',
        f'record:     {result.n_samples} samples at {1 / result.dt:g} Hz '
        f'({result.n_samples * result.dt:.3g} s), axes {", ".join(result.axes)}, '
        f'{result.skipped_samples} skipped; Welch {result.frf.nperseg} x {result.frf.averages}',
        f'fit band:   {result.band_hz[0]:.4g}..{result.band_hz[1]:.4g} Hz, '
        f'{result.fit_points} frequencies with coherence >= {result.options.min_coherence:g}; '
        f'latency {result.latency_samples} samples',
        f'model:      num {_poly(m.num)}  den {_poly(m.den)}  (V -> mrad)'
        + (f'  delay {m.delay_s * 1e3:.4g} ms' if m.delay_s else ''),
        f'            damping {m.damping:.5f}, natural frequency {m.natural_frequency_hz:.4f} Hz',
        f'  frequency fit: num {_poly(f.frequency_fit.num)}  den {_poly(f.frequency_fit.den)}',
        f'fit error:  time domain {f.time_error_before:.4g} % -> {f.time_error_after:.4g} % '
        f'after refinement; frequency domain {f.freq_error_before:.4g} % -> '
        f'{f.freq_error_after:.4g} %',
    ]
    if result.controller_fit is not result.fit:
        c = result.controller_fit.refined
        lines.append(f'controller: num {_poly(c.num)}  den {_poly(c.den)} (second-order fit)')
    fb = result.feedback
    lines.append(
        f'feedback:   alpha {fb.alpha:.6g} V/(rad/s) for damping {fb.target_damping:g} '
        f'(from {fb.damping_before:.4f} to {fb.damping_after:.4f})'
        + (f' -- {fb.note}' if fb.note else '')
    )
    truth = extra.get('truth')
    if truth:
        lines.append(
            f'true plant: num {_poly(truth["model"]["num"])}  den {_poly(truth["model"]["den"])}'
            + (
                f'  delay {truth["model"]["delay_s"] * 1e3:.4g} ms'
                if truth['model']['delay_s']
                else ''
            )
        )
        rel = truth.get('relative_error')
        if rel:
            lines.append(
                '  errors:   ' + ', '.join(f'{k} {100 * v:+.4f} %' for k, v in rel.items())
            )
        mg = truth.get('margins')
        if mg:
            t, fi = mg['true'], mg['fitted']
            lines.append(
                f'  margins:  true GM {t["gain_margin_db"]:.3f} dB PM {t["phase_margin_deg"]:.3f} deg; '
                f'fitted GM {fi["gain_margin_db"]:.3f} dB PM {fi["phase_margin_deg"]:.3f} deg'
            )
            cm = mg.get('controller_model')
            if cm:
                lines.append(
                    f'            controller model GM {cm["gain_margin_db"]:.3f} dB '
                    f'PM {cm["phase_margin_deg"]:.3f} deg (PID of the scenario)'
                )
    for note in result.notes:
        lines.append(f'note: {note}')
    return '\n'.join(lines)


def _margins_dict(mg: Any) -> dict[str, float]:
    return {
        'gain_margin_db': float(mg.gain_margin_db),
        'phase_margin_deg': float(mg.phase_margin_deg),
        'ms': float(mg.ms),
        'f_gain_crossover_hz': float(mg.f_gain_crossover_hz),
    }


def _truth(sim: Any, result: Any, scenario: Any) -> dict[str, Any]:
    from fsm_analysis.prediction import plant_ss
    from fsm_analysis.sysid import loop_margins, relative_errors
    from fsm_control import LoopAnalysis, create
    from fsm_plant_sim.config import SensorConfig

    truth = sim.truth
    out: dict[str, Any] = {'model': truth.as_dict()}
    ctl = result.controller_fit.refined
    rel = relative_errors(result.model, truth) or relative_errors(ctl, truth)
    if rel:
        out['relative_error'] = rel
    loop = scenario.controller.loop
    law = create('pid', loop=loop, shape=(1,))
    plant = sim.plant
    # The scenario's PID on: the simulator's exact true plant; the identified model in the same
    # period model (same latencies); the controller's second-order model (nominal plant).
    fitted_plant = replace(
        plant,
        model=result.model.transfer_model(),
        gain_error=0.0,
        damping_error=0.0,
        stiffness_error=0.0,
        resonances=(),
        sensor=SensorConfig(latency_samples=plant.sensor.latency_samples),
    )
    margins = {
        'controller': 'pid of the scenario',
        'true': _margins_dict(LoopAnalysis.of(law, plant_ss(plant, loop.dt)).margins()),
        'fitted': _margins_dict(LoopAnalysis.of(law, plant_ss(fitted_plant, loop.dt)).margins()),
    }
    if not result.model.is_nominal():
        margins['controller_model'] = _margins_dict(
            loop_margins(
                ctl.nominal(),
                loop,
                measurement_latency=int(plant.sensor.latency_samples),
                command_latency=int(plant.command_latency_samples),
            )
        )
    out['margins'] = margins
    return out


def _out_dir(arg: Path | None) -> Path:
    if arg is not None:
        return arg
    stamp = datetime.now(UTC).strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{stamp}-sysid'


def _disturbance(args: argparse.Namespace) -> int:
    """`--disturbance BAG`: the path from the accelerometer to the disturbance."""
    if not args.bag or args.simulate:
        raise UsageError('--disturbance needs a BAG of a vibration run (not --simulate)')
    from fsm_analysis.scenario import load_scenario
    from fsm_analysis.sysid.path_fit import (
        identify_disturbance_path,
        read_disturbance_bag,
        write_params,
    )

    record = read_disturbance_bag(args.bag, namespace=args.namespace)
    loop = load_scenario(args.scenario).controller.loop
    if abs(loop.dt - record.dt) > 1e-9 * loop.dt:
        import dataclasses

        loop = dataclasses.replace(loop, dt=record.dt)
    fit = identify_disturbance_path(
        accel=record.accel,
        measured=record.measured,
        command=record.command,
        loop=loop,
        latency_samples=args.latency_samples if args.latency_samples is not None else 2,
        skip_s=args.skip,
        min_coherence=0.8 if args.min_coherence is None else args.min_coherence,
        band_hz=tuple(args.band) if args.band else None,
        nperseg=args.nperseg,
        source=record.source,
    )
    out = _out_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = write_params(
        fit, out / 'feedforward.yaml', node=f'/{args.namespace.strip("/")}/controller'
    )
    summary = fit.summary() | {'notes': list(record.notes), 'params_file': str(params)}
    text = json.dumps(summary, indent=2)
    (out / 'disturbance.json').write_text(text + '\n')
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + '\n')
    print(
        f'disturbance path from {record.source}: {fit.samples} samples at {1 / fit.dt:g} Hz, '
        f'fit band {fit.band_hz[0]:.1f}-{fit.band_hz[1]:.1f} Hz'
    )
    for name, a in zip(('tip <- x', 'tilt <- y'), fit.axes, strict=True):
        path = (
            f'mode {a.path_hz:.1f} Hz, zeta {a.path_zeta:.2f}' if a.path_hz > 0 else 'a pure gain'
        )
        print(
            f'  {name}: gain {a.gain:.5g} V/(m/s^2), {path}, lead {a.delay_samples:.2f} samples, '
            f'coherence {a.coherence:.3f}, misfit {a.misfit:.2e} (gain only {a.gain_only_misfit:.2e})'
        )
    for note in record.notes:
        print(f'  note: {note}')
    print(f'parameters: {params}  (fsm-launch --params {params}, or fsm-ctl set)')
    return EXIT_OK


def _run(args: argparse.Namespace) -> int:
    if args.disturbance:
        return _disturbance(args)
    if args.simulate and args.bag:
        raise UsageError('give either BAG or --simulate, not both')
    if not args.simulate and not args.bag:
        raise UsageError('a BAG is required (or --simulate)')
    if args.record is not None and not args.simulate:
        raise UsageError('--record only goes with --simulate')
    from fsm_analysis.sysid import identify, params_yaml, result_dict

    options = _options(args)
    extra: dict[str, Any] = {}
    truth = None
    if args.simulate:
        scenario, sim = _simulated(args)
        record = sim.record
        if args.record is not None:
            from fsm_analysis.sysid.bag import write_sweep_bag

            write_sweep_bag(
                sim.trace,
                args.record,
                namespace=args.namespace,
                velocity_cutoff_hz=scenario.controller.loop.velocity.cutoff_hz,
            )
            print(f'{PROG}: recorded the sweep in {args.record}', file=sys.stderr)
        result = identify(record, options)
        truth = sim.truth
        extra['truth'] = _truth(sim, result, scenario)
        extra['excitation'] = {
            k: getattr(sim.excite, k)
            for k in ('signal', 'amplitude', 'f_lo', 'f_hi', 'period_s', 'seed', 'closed_loop')
        }
    else:
        from fsm_analysis.sysid.bag import read_sweep_bag

        record = read_sweep_bag(args.bag, namespace=args.namespace)
        result = identify(record, options)
    out = _out_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    params = out / 'model.yaml'
    params.write_text(
        params_yaml(result, namespace=args.namespace, include_alpha=not args.no_alpha)
    )
    files['params'] = str(params)
    if not args.no_plots:
        from fsm_analysis.sysid.figures import write_figures

        files.update(write_figures(result, record, out, truth=truth))
    summary = out / 'sysid.json'
    files['json'] = str(summary)
    data = result_dict(result, files=files, extra=extra)
    text = json.dumps(data, indent=2, allow_nan=True)
    summary.write_text(text + '\n')
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + '\n')
    print(_report(result, extra))
    print(f'parameters: {params}  (fsm-launch --params {params})')
    for name, path in files.items():
        if name not in ('params',):
            print(f'{name}: {path}')
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `fsm-sysid`; returns the exit status."""
    return run_main(PROG, _parser, _run, argv, errors=(AnalysisError, BagError))


if __name__ == '__main__':
    sys.exit(main())
