"""Accelerometer feedforward on every feedback mode, each result beside its bound.

For every case (a scenario and a feedback mode) the offline engine runs the mode without
feedforward, then each feedforward in two designs:

- `model`: what a designer has without a measurement: the nominal coupling, a pure gain,
  the known latencies (`fixed`), and the `adaptive` FxNLMS filter from zero weights with
  the same latency lead and no path model;
- `identified`: `fsm-sysid --disturbance` on the run without feedforward (its first seed,
  as a recorded bag would give it): the `fixed` filter it writes, and the `adaptive` filter
  from zero weights with the identified path mode as its input shaping (it learns gain and
  phase around it).

Every case of the study lets the disturbance vary within the period (linear
between samples, `disturbance_hold: linear`): the feedforward faces the half-sample
mismatch of a held command.

Each result is printed beside its bound, computed independently of both filters: the
optimal causal (Wiener) FIR on the same accelerometer readings of the same run. Feedforward
u_ff enters where the law's command does and the law sees only its own share of the command
(`fsm_control.feedforward`), so the error of the loop is affine in the filter,

    e = e_0 + T_ff * (F * z) = e_0 + F * (T_ff * z),

with e_0 the error without feedforward, z the accelerometer readings and T_ff the closed
loop from an input added to the command to the measured error (`LoopAnalysis` with the
feedforward's input). The least-squares F of `BOUND_TAPS` taps over the metric window of
each realization gives the lowest RMS any time-invariant causal filter of that length can
reach on that run: its accelerometer noise, latency, bandwidth and path included.

The metric window starts at `STUDY_SETTLE_S` (the loop's settling plus the 2 s the adaptive
filter is given to converge); the convergence time is reported separately.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from fsm_analysis import paper
from fsm_analysis.engine import BaseMotion, Trace, base_motion, simulate, still_base
from fsm_analysis.errors import ScenarioError
from fsm_analysis.metrics import ErrorMetrics, Spectrum, error_metrics, mean_metrics, spectrum
from fsm_analysis.prediction import plant_ss
from fsm_analysis.scenario import Scenario, load_scenario
from fsm_analysis.sysid.path_fit import DisturbancePathFit, identify_disturbance_path
from fsm_control import DiscreteSS, LoopAnalysis, create
from fsm_control.feedforward import MODES as FEEDFORWARD_MODES
from fsm_control.feedforward import AdaptiveFeedforward, FixedFeedforward, design_lead

FloatArray = NDArray[np.float64]
URAD = 1e6
FEEDFORWARDS: tuple[str, ...] = FEEDFORWARD_MODES  # the law core's list, one home
DESIGNS: tuple[str, ...] = ('model', 'identified')
MODES: tuple[str, ...] = paper.MODES  # the paper's three laws
#: The metric window starts here [s]: the loop's settling and 2 s of learning.
STUDY_SETTLE_S = 3.0
#: Length of the Wiener bound's FIR [taps] (51 ms at 5 kHz: longer than any path's memory).
BOUND_TAPS = 256
#: Window of the convergence measurement [s].
CONVERGENCE_WINDOW_S = 0.25
#: The relative misknowledge of the coupling the study runs (true = nominal x (1 +/- this)).
COUPLING_ERROR = 0.3


@dataclass(frozen=True, kw_only=True)
class StudyCase:
    """One scenario of the study: what runs, and what the fixed design knows of it."""

    name: str
    scenario: Scenario
    #: The coupling the fixed design assumes (V/(m/s^2), per axis).
    nominal_coupling: tuple[float, float]
    #: The coherence between the accelerometer's axis and the disturbance, when stated.
    coherence: float | None = None
    note: str = ''


@dataclass(frozen=True, kw_only=True)
class StudyResult:
    """One scenario x mode x feedforward."""

    scenario: str
    condition: str
    mode: str
    feedforward: str
    design: str  # model | identified ('' without feedforward)
    metrics: ErrorMetrics  # urad, mean over realizations
    ms: float  # peak sensitivity of the feedback loop (feedforward does not change it)
    gm_db: float
    pm_deg: float
    bound: float | None  # urad, Wiener bound (None without feedforward)
    static_rms: float | None  # urad, the same mode without vibration and without feedforward
    floor: float | None  # urad, what the stated coherence leaves (partial coherence only)
    convergence_s: float | None  # adaptive: time to within 10 % of the steady RMS
    command_rms: float  # V
    feedforward_rms: float  # V
    saturated_fraction: float
    spectrum: Spectrum
    dt: float
    #: The identified path the design used (`identified` only).
    fit: dict[str, Any] | None = None

    def as_json(self) -> dict[str, Any]:
        """The `results` entry of `--json`."""
        return {
            'scenario': self.scenario,
            'mode': self.mode,
            'feedforward': self.feedforward,
            'design': self.design,
            'rms': self.metrics.rms,
            'mean': self.metrics.mean,
            'max': self.metrics.max,
            'ms': self.ms,
            'bound': self.bound,
            'gm_db': self.gm_db,
            'pm_deg': self.pm_deg,
            'static_rms': self.static_rms,
            'floor': self.floor,
            'convergence_s': self.convergence_s,
            'command_rms_v': self.command_rms,
            'feedforward_rms_v': self.feedforward_rms,
            'saturated_fraction': self.saturated_fraction,
        }


def _linear_hold(sc: Scenario) -> Scenario:
    return sc.with_(plant=replace(sc.plant, disturbance_hold='linear'))


def study_cases(names: Sequence[str] | None = None) -> list[StudyCase]:
    """The cases of the study (all, or those named)."""
    vib = _linear_hold(load_scenario('paper-vibration'))
    k = vib.plant.coupling
    cases = [
        StudyCase(
            name='paper-static',
            scenario=_linear_hold(load_scenario('paper-static')),
            nominal_coupling=k,
        ),
        StudyCase(name='paper-vibration', scenario=vib, nominal_coupling=k),
    ]
    for sign, label in ((1.0, '+30%'), (-1.0, '-30%')):
        f = 1.0 + sign * COUPLING_ERROR
        true = (k[0] * f, k[1] * f)
        cases.append(
            StudyCase(
                name=f'coupling{label}',
                scenario=vib.with_(
                    name=f'paper-vibration, coupling {label}',
                    plant=replace(vib.plant, coupling=true),
                ),
                nominal_coupling=k,
                note=f'true coupling = nominal x {f:g}: the fixed design assumes the nominal',
            )
        )
    for name in ('ff-dynamic-path', 'model-error', 'airborne'):
        sc = _linear_hold(load_scenario(name))
        cases.append(StudyCase(name=name, scenario=sc, nominal_coupling=k))
    partial = _linear_hold(load_scenario('ff-partial-coherence'))
    cases.append(
        StudyCase(
            name='ff-partial-coherence',
            scenario=partial,
            nominal_coupling=k,
            coherence=coherence_of(partial),
            note='part of the disturbance comes from the base rotation, unseen by the accelerometer',
        )
    )
    if names is None:
        return cases
    known = {c.name: c for c in cases}
    missing = [n for n in names if n not in known]
    if missing:
        msg = f'no feedforward case {", ".join(missing)}; cases: {", ".join(known)}'
        raise ScenarioError(msg)
    return [known[n] for n in names]


def coherence_of(sc: Scenario) -> float:
    """Coherence of the accelerometer's axis with the disturbance (noise aside).

    The rotation is a series of the same spectrum through the same mount, independent of
    the linear one, so d = k a + r s b (a, b independent, equal spectra) has a flat
    coherence with a: k^2 / (k^2 + (r s)^2) per axis (the mean of the two axes).
    """
    if sc.vibration is None:
        return 1.0
    s = sc.vibration.rotation_scale
    vals = []
    for k, r in zip(sc.plant.coupling, sc.plant.rotation_coupling, strict=True):
        total = k * k + (r * s) ** 2
        vals.append(k * k / total if total > 0 else 1.0)
    return float(np.mean(vals))


def model_lead(sc: Scenario, rolloff_hz: float) -> float:
    """The lead of the known latencies (`design_lead`) for a filter with that roll-off."""
    plant = sc.plant
    return design_lead(
        dt=sc.dt,
        accel_latency_samples=plant.accelerometer.latency_samples,
        accel_bandwidth_hz=plant.accelerometer.bandwidth_hz,
        command_latency_samples=plant.command_latency_samples,
        rolloff_hz=rolloff_hz,
        within_period=plant.disturbance_hold == 'linear',
    )


def fixed_design(sc: Scenario, coupling: tuple[float, float]) -> FixedFeedforward:
    """The `fixed` filter a designer builds from the model: the coupling, no path, the lead
    of the known latencies, the default roll-off."""
    base = FixedFeedforward()
    return replace(base, gain=coupling, lead_samples=model_lead(sc, base.rolloff_hz))


def adaptive_design(sc: Scenario, fit: DisturbancePathFit | None = None) -> AdaptiveFeedforward:
    """The `adaptive` filter's prior: the latency lead, and the identified path mode if any."""
    base = AdaptiveFeedforward()
    if fit is None:
        return replace(base, lead_samples=model_lead(sc, 0.0))
    fixed = fit.fixed()
    delay = float(np.mean([a.delay_samples for a in fit.axes]))
    return replace(
        base,
        lead_samples=min(max(delay, 0.0), 20.0),
        path_hz=fixed.path_hz,
        path_zeta=fixed.path_zeta,
    )


def feedforward_loop(sc: Scenario, mode: str) -> LoopAnalysis:
    """The loop of `mode` whose input `d` is an input added to the command (the
    feedforward's): the plant's command column stands in for its disturbance column."""
    plant = plant_ss(sc.plant, sc.dt)
    iu, idist = plant.index('u', output=False), plant.index('d', output=False)
    B = plant.B.copy()
    B[:, idist] = plant.B[:, iu]
    uff_plant = DiscreteSS(
        A=plant.A,
        B=B,
        C=plant.C,
        D=plant.D,
        dt=plant.dt,
        inputs=plant.inputs,
        outputs=plant.outputs,
    )
    ctl = sc.controller
    law = create(mode, loop=ctl.loop, config=ctl.section(mode), shape=(1,))
    return LoopAnalysis.of(law, uff_plant)


def impulse_response(ss: DiscreteSS, *, inp: str, out: str, n: int) -> FloatArray:
    """The first `n` samples of the response of `out` to a unit impulse on `inp`."""
    w = np.zeros((n, len(ss.inputs)))
    w[0, ss.index(inp, output=False)] = 1.0
    return np.asarray(ss.simulate(w)[:, ss.index(out, output=True)], dtype=float)


def wiener_residual(
    e0: FloatArray, z: FloatArray, h: FloatArray, *, start: int, taps: int = BOUND_TAPS
) -> FloatArray:
    """The error left by the best causal FIR on z (least squares over e0[start:]).

    e0: the error without feedforward, z: the accelerometer readings (same axis), h: the
    impulse response from the feedforward's input to the error; all from sample 0.
    """
    n = len(e0)
    q = signal.fftconvolve(z, h)[:n]  # what a unit filter tap 0 does to the error
    rows = n - start
    X = np.empty((rows, taps))
    for j in range(taps):
        lo = start - j
        if lo >= 0:
            X[:, j] = q[lo : lo + rows]
        else:
            X[:-lo, j] = 0.0
            X[-lo:, j] = q[: rows + lo]
    target = e0[start:]
    coef, *_ = np.linalg.lstsq(X, -target, rcond=None)
    return np.asarray(target + X @ coef, dtype=float)


def convergence_time(err: FloatArray, dt: float, *, steady_from: int) -> float:
    """End of the first window whose RMS (over all realizations) is within 10 % of the
    steady RMS (the RMS from `steady_from` on). err: (samples, realizations)."""
    steady = math.sqrt(float(np.mean(err[steady_from:] ** 2)))
    w = max(1, round(CONVERGENCE_WINDOW_S / dt))
    for i in range(0, len(err) - w + 1, w):
        if math.sqrt(float(np.mean(err[i : i + w] ** 2))) <= 1.1 * steady:
            return (i + w) * dt
    return math.inf


def _records(arr: FloatArray, start: int) -> list[FloatArray]:
    n_lanes, n_axes = arr.shape[1], arr.shape[2]
    return [np.ascontiguousarray(arr[start:, j, a]) for j in range(n_lanes) for a in range(n_axes)]


Variant = tuple[str, str]  # (feedforward, design)


def _run_case(
    args: tuple[StudyCase, str, tuple[int, ...], float, float, tuple[Variant, ...]],
) -> list[StudyResult]:
    case, mode, seeds, duration_s, settle_s, variants = args
    sc = case.scenario.with_(
        duration_s=duration_s, settle_s=min(case.scenario.settle_s, settle_s, 0.5 * duration_s)
    )
    n, dt = sc.n_steps, sc.dt
    start = round(settle_s / dt)
    lanes = len(seeds)
    if sc.vibration is not None and sc.condition == 'vibration':
        motion = base_motion(sc.vibration, dt=dt, n_steps=n, seeds=seeds)
    else:
        motion = still_base(n, lanes)
    loop = feedforward_loop(sc, mode)
    mg = loop.margins()

    def run(ff: str, fixed: FixedFeedforward | None, adaptive: AdaptiveFeedforward | None) -> Trace:
        ctl = sc.controller.with_updates({'mode': mode, 'feedforward.mode': ff})
        cfg = ctl.feedforward
        if fixed is not None:
            cfg = replace(cfg, fixed=fixed)
        if adaptive is not None:
            cfg = replace(cfg, adaptive=adaptive)
        ctl = replace(ctl, feedforward=cfg)
        return simulate(controller=ctl, plant=sc.plant, n_steps=n, seeds=seeds, base=motion)

    traces: dict[Variant, Trace] = {('none', ''): run('none', None, None)}
    none = traces[('none', '')]
    fit: DisturbancePathFit | None = None
    if any(d == 'identified' for _, d in variants) and sc.condition == 'vibration':
        # the first seed's run, as a recorded bag of it would give it to fsm-sysid
        fit = identify_disturbance_path(
            accel=none.accel[:, 0] if none.accel is not None else np.zeros((n, 2)),
            measured=none.measured[:, 0],
            command=none.command[:, 0],
            loop=sc.controller.loop,
            source=f'{case.name}/{mode} without feedforward, seed {seeds[0]}',
        )
    for ff, design in variants:
        if ff == 'none':
            continue
        if design == 'identified' and fit is None:
            continue  # nothing to identify without vibration
        if ff == 'fixed':
            fx = (
                fit.fixed()
                if design == 'identified' and fit is not None
                else fixed_design(sc, case.nominal_coupling)
            )
            traces[(ff, design)] = run('fixed', fx, None)
        else:
            traces[(ff, design)] = run(
                'adaptive', None, adaptive_design(sc, fit if design == 'identified' else None)
            )
    bound: float | None = None
    if len(traces) > 1:
        assert none.accel is not None
        h = impulse_response(loop.closed, inp='d', out='e_meas', n=min(n, 4000))
        rms = []
        for j in range(lanes):
            for a in range(2):
                res = wiener_residual(none.error[:, j, a], none.accel[:, j, a], h, start=start)
                rms.append(math.sqrt(float(np.mean(res**2))))
        bound = float(np.mean(rms)) * URAD
    out = []
    for (ff, design), tr in traces.items():
        recs = _records(tr.error, start)
        metrics = mean_metrics(recs).scaled(URAD)
        conv = None
        if ff == 'adaptive' and sc.condition == 'vibration':
            err = tr.error.reshape(n, -1)
            conv = convergence_time(err, dt, steady_from=max(start, n // 2))
        cmd = tr.command[start:]
        uff = tr.feedforward[start:] if tr.feedforward is not None else np.zeros_like(cmd)
        lim = sc.plant.command_limit
        out.append(
            StudyResult(
                scenario=case.name,
                condition=sc.condition,
                mode=mode,
                feedforward=ff,
                design=design,
                metrics=metrics,
                ms=mg.ms,
                gm_db=mg.gain_margin_db,
                pm_deg=mg.phase_margin_deg,
                bound=None if ff == 'none' else bound,
                static_rms=None,
                floor=None,
                convergence_s=conv,
                command_rms=float(np.sqrt(np.mean(cmd**2))),
                feedforward_rms=float(np.sqrt(np.mean(uff**2))),
                saturated_fraction=float(np.mean(np.abs(cmd) >= lim * (1 - 1e-12))),
                spectrum=spectrum(recs, dt),
                dt=dt,
                fit=fit.summary() if fit is not None and design == 'identified' else None,
            )
        )
    return out


@dataclass(frozen=True, kw_only=True)
class Study:
    """All results of a run, and how it ran."""

    results: tuple[StudyResult, ...]
    cases: tuple[StudyCase, ...]
    seeds: tuple[int, ...]
    duration_s: float
    settle_s: float

    def get(self, scenario: str, mode: str, feedforward: str, design: str = 'model') -> StudyResult:
        """One result (`design` is ignored for `none`)."""
        for r in self.results:
            if (r.scenario, r.mode, r.feedforward) == (scenario, mode, feedforward) and (
                feedforward == 'none' or r.design == design
            ):
                return r
        msg = f'no result {scenario}/{mode}/{feedforward}/{design}'
        raise KeyError(msg)


def run_study(
    cases: Sequence[StudyCase] | None = None,
    *,
    modes: Sequence[str] = MODES,
    feedforwards: Sequence[str] = FEEDFORWARDS,
    designs: Sequence[str] = DESIGNS,
    seeds: Sequence[int] = (0, 1, 2),
    duration_s: float = 10.0,
    settle_s: float = STUDY_SETTLE_S,
    jobs: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> Study:
    """Run every case under every mode and feedforward."""
    cases = list(cases if cases is not None else study_cases())
    for ff in feedforwards:
        if ff not in FEEDFORWARDS:
            msg = f'unknown feedforward {ff!r}; available: {", ".join(FEEDFORWARDS)}'
            raise ScenarioError(msg)
    if not 0 <= settle_s < duration_s:
        msg = f'settle_s must be in [0, duration_s), got {settle_s}'
        raise ScenarioError(msg)
    for d in designs:
        if d not in DESIGNS:
            msg = f'unknown design {d!r}; available: {", ".join(DESIGNS)}'
            raise ScenarioError(msg)
    variants = tuple((f, d) for f in feedforwards if f != 'none' for d in designs)
    seeds = tuple(int(s) for s in seeds)
    tasks = [
        (c, m, seeds, float(duration_s), float(settle_s), variants) for c in cases for m in modes
    ]
    static = next((c for c in cases if c.scenario.condition == 'static'), None)
    results: list[StudyResult] = []
    workers = jobs if jobs is not None else min(len(tasks), os.cpu_count() or 1)
    done = 0

    def collect(res: list[StudyResult]) -> None:
        nonlocal done
        results.extend(res)
        done += 1
        if progress is not None:
            progress(f'{done}/{len(tasks)} cases done ({res[0].scenario}/{res[0].mode})')

    if workers > 1 and len(tasks) > 1:
        ctx = multiprocessing.get_context('fork')
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for res in pool.map(_run_case, tasks):
                collect(res)
    else:
        for task in tasks:
            collect(_run_case(task))
    # Each mode's static floor (the same mode, no vibration, no feedforward), and what the
    # stated coherence leaves of the vibration error of the mode without feedforward.
    by_key = {(r.scenario, r.mode, r.feedforward): r for r in results if r.feedforward == 'none'}
    final = []
    for r in results:
        st = by_key.get((static.name, r.mode, 'none')) if static is not None else None
        st_rms = st.metrics.rms if st is not None else None
        case = next(c for c in cases if c.name == r.scenario)
        floor = None
        if case.coherence is not None and case.coherence < 1.0 and st_rms is not None:
            none = by_key.get((r.scenario, r.mode, 'none'))
            if none is not None:
                vib2 = max(none.metrics.rms**2 - st_rms**2, 0.0)
                floor = math.sqrt(st_rms**2 + (1.0 - case.coherence) * vib2)
        final.append(replace(r, static_rms=st_rms, floor=floor))
    order = {(c.name, m): i for i, (c, m) in enumerate((c, m) for c in cases for m in modes)}
    ff_order = {f: i for i, f in enumerate(FEEDFORWARDS)}
    d_order = {'': 0, **{d: i + 1 for i, d in enumerate(DESIGNS)}}
    final.sort(
        key=lambda r: (order[(r.scenario, r.mode)], d_order[r.design], ff_order[r.feedforward])
    )
    return Study(
        results=tuple(final),
        cases=tuple(cases),
        seeds=seeds,
        duration_s=float(duration_s),
        settle_s=float(settle_s),
    )


def _num(v: float | None, fmt: str = '{:.2f}') -> str:
    if v is None:
        return '-'
    if not math.isfinite(v):
        return 'never'
    return fmt.format(v)


def report(study: Study) -> str:
    """The table: every mode without and with feedforward, each beside its bound."""
    lines = [
        'Accelerometer feedforward (fsm-experiment run feedforward): measured error after '
        f'{study.settle_s:g} s of {study.duration_s:g} s, seeds {list(study.seeds)}, urad',
        'The disturbance varies within the period (linear between samples). design model: the '
        'nominal coupling as a pure gain and the known latencies; identified: fsm-sysid '
        '--disturbance on the run without feedforward. Adaptive filters start from zero '
        'weights. bound = optimal causal (Wiener) FIR on the same accelerometer readings '
        f'({BOUND_TAPS} taps), computed independently of the filters.',
        '',
    ]
    header = (
        f'{"scenario":<22} {"mode":<5} {"feedforward":<20} {"RMS":>8} {"MEAN":>8} {"MAX":>8} '
        f'{"bound":>7} {"static":>7} {"conv s":>7} {"Ms":>5} {"GM dB":>6} {"PM":>5}'
    )
    lines += [header, '-' * len(header)]
    for case in study.cases:
        rows = [r for r in study.results if r.scenario == case.name]
        if not rows:
            continue
        if case.note:
            lines.append(f'  ({case.name}: {case.note})')
        for r in rows:
            label = r.feedforward if not r.design else f'{r.feedforward} ({r.design})'
            lines.append(
                f'{r.scenario:<22} {r.mode:<5} {label:<20} {r.metrics.rms:8.2f} '
                f'{r.metrics.mean:8.2f} {r.metrics.max:8.2f} {_num(r.bound):>7} '
                f'{_num(r.static_rms):>7} {_num(r.convergence_s):>7} {r.ms:5.2f} '
                f'{r.gm_db:6.1f} {r.pm_deg:5.1f}'
            )
        if case.coherence is not None and case.coherence < 1.0:
            for m in dict.fromkeys(r.mode for r in rows):
                fl = next((r.floor for r in rows if r.mode == m and r.floor is not None), None)
                best = min(
                    (r.metrics.rms for r in rows if r.mode == m and r.feedforward != 'none'),
                    default=None,
                )
                lines.append(
                    f'  {m}: coherence {case.coherence:.2f} leaves a floor of {_num(fl)} urad; '
                    f'best feedforward {_num(best)} urad'
                )
    lines.append('')
    lines.extend(_checks(study))
    return '\n'.join(lines)


def _checks(study: Study) -> list[str]:
    """What the figures say against their goals and bounds (the report tells the truth)."""
    out = ['Checks:']
    for r in study.results:
        if r.feedforward == 'none':
            continue
        if r.bound is not None and r.metrics.rms < 0.99 * r.bound:
            out.append(
                f'  BUG: {r.scenario}/{r.mode}/{r.feedforward} ({r.design}) {r.metrics.rms:.2f} '
                f'is below its bound {r.bound:.2f}'
            )
        if r.static_rms is not None and r.metrics.rms < 0.99 * r.static_rms:
            out.append(
                f'  BUG: {r.scenario}/{r.mode}/{r.feedforward} ({r.design}) {r.metrics.rms:.2f} '
                f'is below the static floor {r.static_rms:.2f}'
            )
    if len(out) == 1:
        out.append("  no result below its bound or its mode's static floor")
    return out


def results_json(study: Study) -> list[dict[str, Any]]:
    """`results` of `--json`."""
    return [r.as_json() for r in study.results]


__all__ = [
    'FEEDFORWARDS',
    'BaseMotion',
    'Study',
    'StudyCase',
    'StudyResult',
    'coherence_of',
    'convergence_time',
    'error_metrics',
    'feedforward_loop',
    'fixed_design',
    'impulse_response',
    'report',
    'results_json',
    'run_study',
    'study_cases',
    'wiener_residual',
]
