"""`fsm-experiment tune`: robust auto-tuning of one mode (`fsm_analysis.autotune`).

fsm-experiment tune --mode MODE [--ms 2.0] [--gm DB] [--pm DEG]
                    [--uncertainty SCENARIO|FILE] [--disturbance PROFILE|BAG] [--variants N]
                    [--scenario NAME|FILE] [--cluster ADDRESS|local:N] [--with-pid]
                    --out params.yaml [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from fsm_msgs_py.commandline import integer, positive

BASE = 'paper-vibration'


def add_parser(sub: Any) -> None:
    """The `tune` sub-command."""
    p = sub.add_parser(
        'tune', help='robust auto-tuning: min predicted RMS s.t. worst-case Ms/GM/PM'
    )
    p.add_argument('--mode', required=True, help='pid, dob or arc')
    p.add_argument('--ms', type=positive, default=2.0, help='bound on Ms (> 1, default 2)')
    p.add_argument('--gm', type=positive, default=None, help='bound on |gain margin| [dB]')
    p.add_argument('--pm', type=positive, default=None, help='bound on |phase margin| [deg]')
    p.add_argument(
        '--uncertainty',
        default='model-error',
        help="bundled scenario or uncertainty YAML (montecarlo's); 'none': nominal plant only",
    )
    p.add_argument(
        '--disturbance',
        default=None,
        help="vibration profile name/file, or a bag (its base_accel); default: the scenario's",
    )
    p.add_argument('--variants', type=integer(0), default=16, help='sampled plants (default 16)')
    p.add_argument('--sample-seed', type=integer(0), default=0, help='seed of the variant draws')
    p.add_argument('--scenario', default=BASE, help='base scenario (design, nominal plant)')
    p.add_argument('--out', required=True, help='the ROS 2 parameter file to write')
    p.add_argument('--json', default=None, help='write the figures as JSON')
    p.add_argument(
        '--seeds', type=integer(0), default=3, help='seeds of the check simulation (0: skip)'
    )
    p.add_argument('--duration', type=positive, default=2.0, help='seconds per check run')
    p.add_argument('--starts', type=integer(1), default=3, help='SLSQP starts per search')
    p.add_argument(
        '--with-pid',
        action='store_true',
        help=(
            'dob/arc: tune the PID part the add-on runs on too (pid.p, pid.i, pid.d, '
            'pid.d_cutoff_hz; the file then sets them, for every mode)'
        ),
    )
    p.add_argument('--namespace', default='fsm', help='node namespace of the file')
    p.add_argument(
        '--cluster',
        default=None,
        help='local:N (N local Dask workers) or a scheduler address: the searches run there',
    )


def _fmt(x: float, spec: str = '.3f') -> str:
    return format(x, spec) if math.isfinite(x) else 'inf'


def run(args: argparse.Namespace) -> int:
    """Tune, report, write the parameter file (and the JSON)."""
    from fsm_analysis.errors import ScenarioError
    from fsm_control.errors import ConfigError

    try:
        return _run(args)
    except ConfigError as exc:  # a scenario value the controller rejects
        raise ScenarioError(str(exc)) from None


def _run(args: argparse.Namespace) -> int:
    from fsm_analysis import autotune as at
    from fsm_analysis.cluster import open_backend, parse_cluster
    from fsm_analysis.errors import ScenarioError
    from fsm_analysis.experiment import URAD, run_experiment
    from fsm_analysis.montecarlo import load_uncertainty
    from fsm_analysis.scenario import load_scenario
    from fsm_analysis.sysid.export import ros_params_yaml

    t0 = time.perf_counter()
    bounds = at.Bounds(ms=args.ms, gm_db=args.gm, pm_deg=args.pm)
    if args.mode not in at.KNOBS:
        msg = f'unknown mode {args.mode!r} for tuning; available: {", ".join(at.KNOBS)}'
        raise ScenarioError(msg)
    sc = load_scenario(args.scenario)
    unc = None if args.uncertainty == 'none' else load_uncertainty(args.uncertainty)
    sim_sc = sc
    if args.disturbance is None:
        spectrum = at.scenario_spectrum(sc)
    elif Path(args.disturbance).is_dir() or Path(args.disturbance).suffix == '.mcap':
        spectrum = at.bag_spectrum(args.disturbance, sc, namespace=args.namespace)
    elif args.disturbance.endswith(('/', '.db3')):
        msg = f'no bag {args.disturbance!r}'
        raise ScenarioError(msg)
    else:
        sim_sc = at.with_profile(sc, args.disturbance)
        spectrum = at.scenario_spectrum(sim_sc)
    plants = at.plant_set(sc, unc, variants=args.variants, sample_seed=args.sample_seed)
    problem = at.Problem(
        scenario=sc,
        mode=args.mode,
        bounds=bounds,
        spectrum=spectrum,
        plants=plants,
        starts=args.starts,
        knobs=at.knobs_of(args.mode, with_pid=args.with_pid),
    )
    # Progress only on a terminal: a failing run says one line on stderr, the error.
    tty = sys.stderr.isatty()
    spec = parse_cluster(args.cluster) if args.cluster else None
    with open_backend(spec) as backend:
        result = at.tune(
            problem,
            progress=(lambda m: print(f'  {m}', file=sys.stderr, flush=True)) if tty else None,
            backend=backend,
        )
    print(
        f'Tuned {args.mode} on {sc.name}: {bounds.describe()} on {len(plants)} plants '
        f'({unc.name if unc else "nominal only"}), disturbance {spectrum.source}'
    )
    tuned_params = at.params(result, sc)
    sims: dict[str, float] = {}
    if args.seeds:
        for tag, assessment in (('design', result.design), ('tuned', result.tuned)):
            ctl = problem.controller(assessment.values)
            res = run_experiment(
                [sim_sc.with_(controller=ctl)],
                modes=[args.mode],
                seeds=list(range(args.seeds)),
                duration_s=args.duration,
                jobs=1,
            )
            sims[tag] = res.cases[0].metrics.rms
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    head = (
        f'# fsm-experiment tune --mode {args.mode}: {bounds.describe()} over {len(plants)} '
        f'plants ({unc.name if unc else "nominal only"}); disturbance {spectrum.source}\n'
        f'# predicted RMS {result.tuned.predicted_rms * URAD:.3f} urad '
        f'(rule-based {result.design.predicted_rms * URAD:.3f}); worst-case Ms '
        f'{result.tuned.worst_ms:.3f}\n'
    )
    out.write_text(head + ros_params_yaml({'controller': tuned_params}, namespace=args.namespace))
    rows = [('rule-based', result.design), ('tuned', result.tuned)]
    print(
        f'{"design":10s} {"Ms nom":>7s} {"GM nom":>7s} {"PM nom":>7s} {"Ms worst":>8s} '
        f'{"GM worst":>8s} {"PM worst":>8s} {"pred RMS":>9s} {"sim RMS":>8s}'
    )
    for tag, a in rows:
        sim = sims.get('design' if tag == 'rule-based' else 'tuned', math.nan)
        print(
            f'{tag:10s} {a.nominal.ms:7.3f} {at.margin_db(a.nominal.gain_margin):7.2f} '
            f'{abs(a.nominal.phase_margin_deg):7.1f} {_fmt(a.worst_ms):>8s} '
            f'{_fmt(a.worst_gm_db, ".2f"):>8s} {_fmt(a.worst_pm_deg, ".1f"):>8s} '
            f'{a.predicted_rms * URAD:9.3f} {_fmt(sim):>8s}'
        )
    print('(GM in dB, either side; PM in deg; RMS in urad: predicted on the nominal plant,')
    print(f' simulated on {sim_sc.name}, {args.seeds} seeds x {args.duration:g} s)')
    print('gains:')
    for name, value in tuned_params.items():
        was = result.design.values.get(name)
        edge = ''
        if name in problem.knobs and was:
            lo, hi = at.search_box(name, was, sc.dt)
            if min(abs(math.log(value / lo)), abs(math.log(value / hi))) < 1e-6:
                edge = '   [at the edge of the search box]'
        print(f'  {name:18s} {value!s:>12s}' + (f'   (rule-based {was:.6g})' if was else '') + edge)
    print(f'\nWrote {out}; apply live with:')
    for name, value in tuned_params.items():
        if name != 'mode':
            print(f'  fsm-ctl set controller {name} {value}')
    print(f'  fsm-ctl mode {args.mode}')
    print(f'({result.evaluations} evaluations, {time.perf_counter() - t0:.1f} s)')
    if args.json:

        def fig(a: at.Assessment, sim: float | None) -> dict[str, Any]:
            def num(x: float) -> float | None:
                return x if math.isfinite(x) else None

            return {
                'values': dict(a.values),
                'nominal': {
                    'ms': a.nominal.ms,
                    'gm_db': num(at.margin_db(a.nominal.gain_margin)),
                    'pm_deg': num(abs(a.nominal.phase_margin_deg)),
                },
                'worst': {
                    'ms': num(a.worst_ms),
                    'gm_db': num(a.worst_gm_db),
                    'pm_deg': num(a.worst_pm_deg),
                    'ms_plant': a.worst_ms_plant,
                },
                'predicted_rms': a.predicted_rms * URAD,
                'simulated_rms': sim,
                'stable': a.stable,
            }

        doc = {
            'mode': args.mode,
            'bounds': {'ms': bounds.ms, 'gm_db': bounds.gm_db, 'pm_deg': bounds.pm_deg},
            'uncertainty': unc.as_dict() if unc else None,
            'plants': len(plants),
            'disturbance': spectrum.source,
            'design': fig(result.design, sims.get('design')),
            'tuned': fig(result.tuned, sims.get('tuned')),
            'params': tuned_params,
            'params_file': str(out),
            'simulation': {
                'scenario': sim_sc.name,
                'seeds': args.seeds,
                'duration_s': args.duration,
            },
            'evaluations': result.evaluations,
            'units': {'rms': 'urad'},
            'wall_time_s': time.perf_counter() - t0,
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    return 0
