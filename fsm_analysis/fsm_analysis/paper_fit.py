"""What the paper's numbers imply: fit the quantities it does not publish to its tables.

The paper publishes the RMS error of PID, PID+DOB and PID+ARC, static (Table 2) and under
vibration (Table 3), but none of the gains, filters, noise or coupling behind them. This
module fits those (PID p, i, d and derivative filter; DOB Q cutoff and order; ARC K and
Gamma; sensor-noise RMS; coupling) to all six RMS cells at once, on the plant of equation
(1) with the latencies of the `paper-vibration` scenario, held fixed.

The inner loop is the exact discrete closed loop of `fsm_control.LoopAnalysis`: the static
cell is the sensor noise through it (discrete Lyapunov equation), the vibration cell adds
the disturbance through it (the frequency-domain predictor of `fsm_analysis.prediction` on
a log grid). No time-domain simulation runs inside the optimisation; the final fit is
re-predicted with `prediction.predict` on its full grid and, on request, checked with the
engine. Least squares on the log-ratios fit/paper, over log-parameters with bounds, from
several seeded starts (the problem has many local minima). An unstable loop is a large
residual, not an error. A second fit bounds the peak sensitivity (Ms <= 2 by default) of
every loop: the comparison of the two fits is the finding.

A bound that needs no fit: the measured static error is -S n, so a loop's noise RMS is at
most Ms sigma, and sigma is at most the PID static RMS (Bode's sensitivity integral makes
the mean of |S|^2 at least 1). Table 2's DOB/PID ratio of 19.8 therefore needs Ms >= 19.8
on the DOB loop whatever its gains.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from fsm_analysis import paper
from fsm_analysis.errors import ScenarioError
from fsm_analysis.experiment import run_experiment
from fsm_analysis.prediction import (
    loop_analysis,
    mirror_accel_psd,
    noise_variance_gain,
    plant_ss,
    predict,
)
from fsm_analysis.scenario import Scenario, load_scenario
from fsm_control import LoopAnalysis, create

FloatArray = NDArray[np.float64]

URAD: Final = 1e-6
#: The fitted continuous quantities, their units and bounds (fitted as logs).
PARAMETERS: Final[tuple[tuple[str, str, float, float], ...]] = (
    ('pid.p', 'V/rad', 1.0, 1e4),
    ('pid.i', 'V/(rad s)', 10.0, 1e7),
    ('pid.d', 'V s/rad', 1e-4, 10.0),
    ('pid.d_cutoff_hz', 'Hz', 20.0, 2400.0),
    ('dob.q_cutoff_hz', 'Hz', 5.0, 2400.0),
    ('arc.k', 'V s/rad', 1e-3, 20.0),
    ('arc.gamma', 'V/rad', 1e-2, 1e5),
    ('noise_rms', 'rad', 1e-8, 1e-5),
    ('coupling', 'V/(m/s^2)', 1e-5, 1e-1),
)
NAMES: Final = tuple(p[0] for p in PARAMETERS)
#: The DOB's Q order is an integer: each start takes one from this set in turn.
Q_ORDERS: Final = (2, 3, 4)
#: Which fitted names shape the loop of each mode (the cache key of a mode's loop).
_MODE_PARAMS: Final = {
    'pid': ('pid.p', 'pid.i', 'pid.d', 'pid.d_cutoff_hz'),
    'dob': ('pid.p', 'pid.i', 'pid.d', 'pid.d_cutoff_hz', 'dob.q_cutoff_hz'),
    'arc': ('pid.p', 'pid.i', 'pid.d', 'pid.d_cutoff_hz', 'arc.k', 'arc.gamma'),
}
#: Residual (log-ratio) of a cell whose loop is unstable, plus its distance past |z| = 1.
UNSTABLE_RESIDUAL: Final = 5.0
#: Weight of the margin constraint's residual, per unit of log(Ms / ms_max).
MARGIN_WEIGHT: Final = 100.0
#: The unconstrained problem is underdetermined (9 values, 6 cells): among the fits that
#: meet the cells, a weak residual TIE_BREAK * log(Ms) per loop picks the more robust ones
#: (3e-4 x log(4000) = 0.25 % of one cell for the edge-of-stability DOB), so the margins
#: reported lean towards those the cells need.
TIE_BREAK: Final = 3e-4
DEFAULT_MS_MAX: Final = 2.0


def cells_of(
    tables: dict[str, dict[str, dict[str, float]]] = paper.TABLES,
) -> dict[str, dict[str, float]]:
    """The six RMS cells [urad], `cells[condition][mode]`."""
    return {c: {m: tables[c][m]['rms'] for m in paper.MODES} for c in paper.CONDITIONS}


@dataclass(frozen=True, kw_only=True)
class LoopMargins:
    """Margins of one fitted loop (`LoopAnalysis.margins()`)."""

    ms: float
    f_ms_hz: float
    gm_db: float
    pm_deg: float
    tau_s: float  # slowest closed-loop time constant, -dt / ln max|pole|

    def as_dict(self) -> dict[str, float | None]:
        """JSON form (an infinite margin is null)."""
        return {
            k: (v if math.isfinite(v) else None)
            for k, v in (
                ('ms', self.ms),
                ('f_ms_hz', self.f_ms_hz),
                ('gm_db', self.gm_db),
                ('pm_deg', self.pm_deg),
                ('tau_s', self.tau_s),
            )
        }


@dataclass(frozen=True, kw_only=True)
class FitResult:
    """One fit: the values, the six cells it gives and the margins of its loops."""

    label: str
    ms_max: float | None
    values: dict[str, float]  # NAMES and 'dob.q_order'
    fit: dict[str, dict[str, float]]  # exact prediction [urad], [condition][mode]
    paper: dict[str, dict[str, float]]
    margins: dict[str, LoopMargins]
    start_costs: tuple[float, ...]  # final cost of every start (the local minima)
    best_start: int
    engine: dict[str, dict[str, float]] | None = None  # time-domain check [urad]
    engine_seeds: tuple[int, ...] = ()
    engine_duration_s: float = 0.0
    wall_s: float = 0.0

    def residual_pct(self, condition: str, mode: str) -> float:
        """(fit / paper - 1) in percent."""
        return 100.0 * (self.fit[condition][mode] / self.paper[condition][mode] - 1.0)

    @property
    def worst_residual_pct(self) -> float:
        """Largest |residual| over the six cells."""
        return max(abs(self.residual_pct(c, m)) for c in paper.CONDITIONS for m in paper.MODES)

    @property
    def worst_ms(self) -> float:
        """Largest Ms over the three loops."""
        return max(m.ms for m in self.margins.values())

    def as_dict(self) -> dict[str, Any]:
        """JSON form: cells.<condition>.<mode>, margins.<mode>, values."""
        cells: dict[str, dict[str, dict[str, float]]] = {}
        for c in paper.CONDITIONS:
            cells[c] = {}
            for m in paper.MODES:
                cell = {
                    'paper': self.paper[c][m],
                    'fit': self.fit[c][m],
                    'residual_pct': self.residual_pct(c, m),
                }
                if self.engine is not None:
                    cell['engine'] = self.engine[c][m]
                cells[c][m] = cell
        return {
            'ms_max': self.ms_max,
            'cells': cells,
            'margins': {m: self.margins[m].as_dict() for m in paper.MODES},
            'values': dict(self.values),
            'start_costs': list(self.start_costs),
            'best_start': self.best_start,
            'engine_seeds': list(self.engine_seeds),
            'engine_duration_s': self.engine_duration_s,
            'wall_s': self.wall_s,
        }


@dataclass(frozen=True, kw_only=True)
class PaperFit:
    """The unconstrained fit, the margin-constrained one and what they say together."""

    unconstrained: FitResult
    robust: FitResult
    seed: int
    starts: int
    latency: dict[str, int]
    conclusion: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form: the unconstrained fit at the top level, the constrained under 'robust'."""
        return self.unconstrained.as_dict() | {
            'robust': self.robust.as_dict(),
            'seed': self.seed,
            'starts': self.starts,
            'latency_samples': dict(self.latency),
            'plant': 'paper eq. (1), latencies of paper-vibration (fixed)',
            'conclusion': self.conclusion,
        }


@dataclass(frozen=True)
class _ModeTerms:
    """A mode's loop per unit noise and unit coupling."""

    stable: bool
    radius: float  # largest closed-loop pole modulus
    noise: float  # static RMS per unit sensor-noise RMS
    disturbance: float  # vibration RMS from the disturbance per unit coupling [rad]
    ms: float  # max |S| on the fit grid


def fit_grid(dt: float, points: int = 800) -> FloatArray:
    """Log grid, 1 Hz to Nyquist: within 1e-5 of `prediction.frequency_grid` for these loops."""
    # The table profile is zero below 5 Hz; 0.9 % steps still put ~10 points across the
    # mount resonance's half-power band (22 Hz, zeta 0.05), 10x fewer points than the full grid.
    return np.geomspace(1.0, 0.5 / dt * (1 - 1e-9), points)


def refined_grid(f: FloatArray, poles: NDArray[np.complex128], dt: float) -> FloatArray:
    """`f` with points of their own around every lightly damped pole (`f` itself if none).

    A pole at radius r has a half-power half-width of (1 - r)/(2 pi dt) Hz: near the
    stability edge far below the steps of any fixed grid (0.05 Hz at |z| = 1 - 6.5e-5).
    """
    light = poles[(np.abs(poles) > 0.98) & (np.abs(np.angle(poles)) > 2 * math.pi * dt)]
    if light.size == 0:
        return f
    fc = np.abs(np.angle(light)) / (2 * math.pi * dt)
    bw = (1 - np.abs(light)) / (2 * math.pi * dt)
    extra = (fc[:, None] + bw[:, None] * np.sinh(np.linspace(-8, 8, 81))[None]).ravel()
    return np.union1d(f, extra[(extra > f[0]) & (extra < f[-1])])


class _Problem:
    """The residuals of one fit (cached per mode: a change of K rebuilds only the ARC loop)."""

    def __init__(
        self,
        base: Scenario,
        targets: dict[str, dict[str, float]],
        *,
        q_order: int,
        ms_max: float | None,
        tie_break: float = 0.0,
    ) -> None:
        if base.vibration is None:
            msg = 'paper-fit needs a vibration scenario'
            raise ScenarioError(msg)
        if base.plant.sensor.noise_color_hz is not None:
            msg = 'paper-fit assumes white sensor noise'
            raise ScenarioError(msg)
        self.base = base
        self.plant = plant_ss(base.plant, base.dt)  # fixed: built once
        self.f = fit_grid(base.dt)
        self.accel = mirror_accel_psd(base.vibration, self.f)
        self.log_targets = np.log(
            [targets[c][m] * URAD for c in paper.CONDITIONS for m in paper.MODES]
        )
        self.q_order = q_order
        self.ms_max = ms_max
        self.tie_break = tie_break
        self.cache: dict[tuple[str, tuple[float, ...]], _ModeTerms] = {}

    def law_config(self, mode: str, v: dict[str, float]) -> tuple[Any, Any]:
        ctl = self.base.controller
        pid = replace(
            ctl.loop.pid, p=v['pid.p'], i=v['pid.i'], d=v['pid.d'], d_cutoff_hz=v['pid.d_cutoff_hz']
        )
        loop = replace(ctl.loop, pid=pid)
        section = ctl.section(mode)
        if mode == 'dob':
            section = replace(section, q_cutoff_hz=v['dob.q_cutoff_hz'], q_order=self.q_order)
        elif mode == 'arc':
            section = replace(section, k=v['arc.k'], gamma=v['arc.gamma'])
        return loop, section

    def terms(self, mode: str, v: dict[str, float]) -> _ModeTerms:
        key = (mode, tuple(v[n] for n in _MODE_PARAMS[mode]))
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        loop, section = self.law_config(mode, v)
        an = LoopAnalysis.of(create(mode, loop=loop, config=section, shape=(1,)), self.plant)
        poles = an.closed.poles()
        radius = float(np.max(np.abs(poles)))
        if radius >= 1.0:
            out = _ModeTerms(
                stable=False, radius=radius, noise=math.nan, disturbance=math.nan, ms=math.inf
            )
        else:
            cl = an.closed
            f, accel = self.grid_for(poles)
            h = cl.freqresp(f)
            ie = cl.index('e_meas', output=True)
            h_d = h[:, ie, cl.index('d', output=False)]
            h_n = h[:, ie, cl.index('n', output=False)]
            dist = math.sqrt(float(np.trapezoid(np.abs(h_d) ** 2 * accel, f)))
            out = _ModeTerms(
                stable=True,
                radius=radius,
                noise=math.sqrt(noise_variance_gain(an, method='bilinear')),
                disturbance=dist,
                ms=float(np.max(np.abs(h_n))),  # measured error is -S n
            )
        if len(self.cache) > 4096:
            self.cache.clear()
        self.cache[key] = out
        return out

    def grid_for(self, poles: NDArray[np.complex128]) -> tuple[FloatArray, FloatArray]:
        """The fit grid refined at the loop's lightly damped poles, and the PSD on it."""
        f = refined_grid(self.f, poles, self.base.dt)
        if f is self.f:
            return self.f, self.accel
        assert self.base.vibration is not None
        return f, mirror_accel_psd(self.base.vibration, f)

    def values(self, x: FloatArray) -> dict[str, float]:
        return {n: float(math.exp(xi)) for n, xi in zip(NAMES, x, strict=True)}

    def residuals(self, x: FloatArray) -> FloatArray:
        v = self.values(x)
        sigma, k = v['noise_rms'], v['coupling']
        static: list[float] = []
        vib: list[float] = []
        margin: list[float] = []
        for i, mode in enumerate(paper.MODES):
            t = self.terms(mode, v)
            if not t.stable:
                bad = UNSTABLE_RESIDUAL + 10.0 * (t.radius - 1.0)
                static.append(bad)
                vib.append(bad)
                margin.append(MARGIN_WEIGHT if self.ms_max else 10.0 * self.tie_break)
                continue
            s = sigma * t.noise
            static.append(math.log(s) - self.log_targets[i])
            vib.append(math.log(math.hypot(s, k * t.disturbance)) - self.log_targets[3 + i])
            if self.ms_max:
                margin.append(MARGIN_WEIGHT * max(0.0, math.log(t.ms / self.ms_max)))
            else:
                margin.append(self.tie_break * math.log(max(t.ms, 1.0)))
        out = static + vib + (margin if self.ms_max or self.tie_break else [])
        return np.asarray(out, dtype=float)


def design_values(base: Scenario) -> dict[str, float]:
    """The scenario's own values (the design rules and the two calibrated knobs)."""
    ctl = base.controller
    pid, dob, arc = ctl.loop.pid, ctl.section('dob'), ctl.section('arc')
    return {
        'pid.p': pid.p,
        'pid.i': pid.i,
        'pid.d': pid.d,
        'pid.d_cutoff_hz': pid.d_cutoff_hz,
        'dob.q_cutoff_hz': dob.q_cutoff_hz,
        'arc.k': arc.k,
        'arc.gamma': arc.gamma,
        'noise_rms': base.plant.sensor.noise_rms,
        'coupling': float(np.mean(base.plant.coupling)),
    }


def _bounds() -> tuple[FloatArray, FloatArray]:
    lo = np.log([p[2] for p in PARAMETERS])
    hi = np.log([p[3] for p in PARAMETERS])
    return lo, hi


def start_points(
    base: Scenario,
    *,
    starts: int,
    seed: int,
    ms_max: float | None = None,
    spread: float = 1.5,
    tries: int = 40,
) -> list[tuple[FloatArray, int]]:
    """Start 0 is the design-rule point; start j > 0 perturbs every log-value by U(-spread, spread).

    Each start draws from its own generator `default_rng([seed, j])` (the same start whatever
    the number of starts) and cycles through the Q orders. A draw with an unstable loop (or,
    with `ms_max`, a loop beyond the bound) is drawn again, up to `tries` times, keeping the
    draw of smallest worst Ms: a start on the unstable plateau has no gradient.
    """
    lo, hi = _bounds()
    x_design = np.log([design_values(base)[n] for n in NAMES])
    inner = 1e-6 * (hi - lo)
    limit = ms_max if ms_max is not None else math.inf
    out = []
    for j in range(starts):
        q = Q_ORDERS[j % len(Q_ORDERS)]
        x = x_design
        if j > 0:
            rng = np.random.default_rng([seed, j])
            check = _Problem(base, cells_of(), q_order=q, ms_max=None)
            best = math.inf
            for _ in range(tries):
                cand = np.clip(
                    x_design + rng.uniform(-spread, spread, len(NAMES)), lo + inner, hi - inner
                )
                v = check.values(cand)
                worst = max(check.terms(m, v).ms for m in paper.MODES)  # inf when unstable
                if worst < best or x is x_design:
                    x, best = cand, worst
                if math.isfinite(worst) and worst <= limit:
                    break
        out.append((np.clip(x, lo + inner, hi - inner), q))
    return out


def fit_scenario(base: Scenario, values: dict[str, float]) -> Scenario:
    """`base` (vibration) with the fitted values."""
    ctl = base.controller.with_updates(
        {n: values[n] for n in NAMES if '.' in n} | {'dob.q_order': int(values['dob.q_order'])}
    )
    sensor = replace(base.plant.sensor, noise_rms=values['noise_rms'])
    k = values['coupling']
    plant = replace(base.plant, sensor=sensor, coupling=(k, k))  # both axes alike
    return base.with_(controller=ctl, plant=plant)


def static_of(vibration: Scenario) -> Scenario:
    """The same set-up with the vibration off (Table 2)."""
    return vibration.with_(
        condition='static', vibration=None, name=vibration.name.replace('vibration', 'static')
    )


def exact_cells(sc: Scenario) -> dict[str, dict[str, float]]:
    """The six cells [urad] by `prediction.predict` on its full grid (raises if unstable)."""
    sta = static_of(sc)
    return {
        'static': {m: predict(sta, m).rms / URAD for m in paper.MODES},
        'vibration': {m: predict(sc, m).rms / URAD for m in paper.MODES},
    }


def loop_margins(sc: Scenario) -> dict[str, LoopMargins]:
    """`LoopAnalysis.margins()` of every mode's loop (Ms refined at lightly damped poles)."""
    out = {}
    for m in paper.MODES:
        an = loop_analysis(sc, m)
        mg = an.margins()
        poles = an.closed.poles()
        radius = float(np.max(np.abs(poles)))
        # margins() samples a fixed grid: near the stability edge the sensitivity peak is
        # narrower than its steps, so |S| is also read at the lightly damped poles
        f = refined_grid(fit_grid(sc.dt), poles, sc.dt)
        s_abs = np.abs(an.sensitivity(f))
        ms, f_ms = mg.ms, mg.f_ms_hz
        if float(np.max(s_abs)) > ms:
            ms, f_ms = float(np.max(s_abs)), float(f[int(np.argmax(s_abs))])
        out[m] = LoopMargins(
            ms=ms,
            f_ms_hz=f_ms,
            gm_db=mg.gain_margin_db,
            pm_deg=mg.phase_margin_deg,
            tau_s=-sc.dt / math.log(radius) if 0 < radius < 1 else math.inf,
        )
    return out


def engine_cells(
    sc: Scenario, *, seeds: Sequence[int], duration_s: float, jobs: int | None = None
) -> dict[str, dict[str, float]]:
    """The six cells [urad] from the time-domain engine (mean over seeds and axes)."""
    res = run_experiment([static_of(sc), sc], seeds=seeds, duration_s=duration_s, jobs=jobs)
    return {c: {m: res.case(c, m).metrics.rms for m in paper.MODES} for c in paper.CONDITIONS}


def fit(
    base: Scenario,
    targets: dict[str, dict[str, float]],
    *,
    starts: int,
    seed: int,
    ms_max: float | None = None,
    max_nfev: int = 60,
    tie_break: float = TIE_BREAK,
    label: str = 'unconstrained',
    points: Sequence[tuple[FloatArray, int]] | None = None,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Least squares from every start; the best one, re-predicted exactly, with its margins."""
    if starts < 1:
        msg = f'starts must be >= 1, got {starts}'
        raise ScenarioError(msg)
    if ms_max is not None and not (ms_max > 1.0):
        msg = f'the Ms bound must be > 1, got {ms_max}'
        raise ScenarioError(msg)
    t0 = time.perf_counter()
    lo, hi = _bounds()
    problems = {
        q: _Problem(base, targets, q_order=q, ms_max=ms_max, tie_break=tie_break) for q in Q_ORDERS
    }
    costs: list[float] = []
    best: tuple[float, FloatArray, int] | None = None
    for j, (x0, q) in enumerate(
        points
        if points is not None
        else start_points(base, starts=starts, seed=seed, ms_max=ms_max)
    ):
        pr = problems[q]
        sol = optimize.least_squares(
            pr.residuals,
            x0,
            bounds=(lo, hi),
            method='trf',
            diff_step=1e-4,
            x_scale=1.0,
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=max_nfev,
        )
        costs.append(float(sol.cost))
        if best is None or sol.cost < best[0]:
            best = (float(sol.cost), np.asarray(sol.x), q)
        if progress:
            progress(
                f'{label}: start {j + 1}/{starts} (Q order {q}) cost {sol.cost:.3g}, '
                f'{time.perf_counter() - t0:.0f} s'
            )
    assert best is not None
    values = problems[best[2]].values(best[1]) | {'dob.q_order': float(best[2])}
    sc = fit_scenario(base, values)
    return FitResult(
        label=label,
        ms_max=ms_max,
        values=values,
        fit=exact_cells(sc),
        paper={c: dict(r) for c, r in targets.items()},
        margins=loop_margins(sc),
        start_costs=tuple(costs),
        best_start=int(np.argmin(costs)),
        wall_s=time.perf_counter() - t0,
    )


def with_engine(
    result: FitResult, base: Scenario, *, seeds: Sequence[int], duration_s: float
) -> FitResult:
    """`result` with the time-domain check of its six cells."""
    cells = engine_cells(fit_scenario(base, result.values), seeds=seeds, duration_s=duration_s)
    return replace(result, engine=cells, engine_seeds=tuple(seeds), engine_duration_s=duration_s)


def conclusion(free: FitResult, robust: FitResult) -> str:
    """The plain statement the two fits support."""
    bound = robust.ms_max or DEFAULT_MS_MAX
    ms = ', '.join(f'{m.upper()} {free.margins[m].ms:.3g}' for m in paper.MODES)
    robust_free = free.worst_ms <= bound * 1.01
    text = f'Unconstrained: all six cells within {free.worst_residual_pct:.1f} % with Ms = {ms}' + (
        ': robust loops.' if robust_free else f': not robust loops (Ms > {bound:g}).'
    )
    worst = max(
        ((c, m) for c in paper.CONDITIONS for m in paper.MODES),
        key=lambda cm: abs(robust.residual_pct(*cm)),
    )
    text += (
        f' With Ms <= {bound:g} on every loop the best fit misses a cell by up to '
        f'{robust.worst_residual_pct:.0f} % (worst: {worst[0]} {worst[1].upper()}, '
        f'{robust.fit[worst[0]][worst[1]]:.2f} urad for {robust.paper[worst[0]][worst[1]]:.2f}).'
    )
    t2 = paper.TABLES['static']
    text += (
        f' No fit is needed for the DOB: its static RMS is at most Ms x sigma and sigma at most'
        f' the PID static RMS, so Table 2 ({t2["dob"]["rms"]:.2f} / {t2["pid"]["rms"]:.2f} urad)'
        f' needs Ms >= {t2["dob"]["rms"] / t2["pid"]["rms"]:.1f} on the DOB loop.'
    )
    if robust_free and free.worst_residual_pct <= 5.0:
        text += ' The tables are consistent with equation (1) at robust margins.'
    else:
        text += (
            ' The published tables are NOT consistent with equation (1) and these latencies'
            f' at robust margins (Ms <= {bound:g}).'
        )
    return text


def run(
    *,
    starts: int,
    seed: int,
    ms_max: float = DEFAULT_MS_MAX,
    verify_seeds: Sequence[int] = (0, 1, 2),
    duration_s: float = 5.0,
    max_nfev: int = 60,
    base: Scenario | None = None,
    progress: Callable[[str], None] | None = None,
) -> PaperFit:
    """Both fits to the paper's six RMS cells, each checked with the engine (`verify_seeds`)."""
    sc = base if base is not None else load_scenario('paper-vibration')
    targets = cells_of()
    fits = []
    for label, bound in (('unconstrained', None), ('robust', ms_max)):
        r = fit(
            sc,
            targets,
            starts=starts,
            seed=seed,
            ms_max=bound,
            max_nfev=max_nfev,
            label=label,
            progress=progress,
        )
        if verify_seeds:
            r = with_engine(r, sc, seeds=verify_seeds, duration_s=duration_s)
        fits.append(r)
    free, robust = fits
    return PaperFit(
        unconstrained=free,
        robust=robust,
        seed=seed,
        starts=starts,
        latency={
            'measurement': sc.plant.sensor.latency_samples,
            'command': sc.plant.command_latency_samples,
        },
        conclusion=conclusion(free, robust),
    )


def _unit(name: str) -> str:
    for n, unit, _, _ in PARAMETERS:
        if n == name:
            return unit
    return ''


def text_report(result: PaperFit) -> str:
    """The two fits side by side: cells, values, margins, conclusion."""
    free, rob = result.unconstrained, result.robust
    lat = result.latency
    lines = [
        f'Plant: paper eq. (1), fixed; latencies of paper-vibration ({lat["measurement"]} measurement + '
        f'{lat["command"]} command samples). {result.starts} starts, seed {result.seed}.',
        '',
        f'{"cell":18s} {"paper":>8s} | {"fit":>8s} {"engine":>8s} {"resid":>7s} | '
        f'{"Ms<=" + format(rob.ms_max or 0, "g"):>8s} {"engine":>8s} {"resid":>7s}   [urad]',
    ]
    for c in paper.CONDITIONS:
        for m in paper.MODES:
            row = f'{c + " " + m.upper():18s} {free.paper[c][m]:8.3f} |'
            for r in (free, rob):
                eng = f'{r.engine[c][m]:8.3f}' if r.engine is not None else f'{"-":>8s}'
                row += f' {r.fit[c][m]:8.3f} {eng} {r.residual_pct(c, m):+6.1f}% |'
            lines.append(row.rstrip(' |'))
    lines += [
        '',
        f'{"value":18s} {"unconstrained":>13s} {"Ms<=" + format(rob.ms_max or 0, "g"):>13s}  unit',
    ]
    for n in (*NAMES, 'dob.q_order'):
        lines.append(f'{n:18s} {free.values[n]:13.5g} {rob.values[n]:13.5g}  {_unit(n)}')
    lines += [
        '',
        f'{"loop":18s} {"Ms":>7s} {"at Hz":>7s} {"GM dB":>7s} {"PM deg":>7s} {"tau s":>8s}',
    ]
    for r in (free, rob):
        for m in paper.MODES:
            g = r.margins[m]
            lines.append(
                f'{r.label + " " + m.upper():18s} {g.ms:7.2f} {g.f_ms_hz:7.0f} {g.gm_db:7.1f} '
                f'{g.pm_deg:7.1f} {g.tau_s:8.3g}'
            )
    for r in (free, rob):
        costs = ', '.join(f'{c:.3g}' for c in r.start_costs)
        lines.append(
            f'{r.label} start costs: {costs} (best: start {r.best_start}), {r.wall_s:.0f} s'
        )
    if free.engine_seeds:
        lines.append(
            f'engine: seeds {list(free.engine_seeds)}, both axes, {free.engine_duration_s:g} s '
            'per run (settling discarded)'
        )
    for r in (free, rob):
        if r.engine is None:
            continue
        for m in paper.MODES:
            off = max(abs(r.engine[c][m] / r.fit[c][m] - 1) for c in paper.CONDITIONS)
            if off <= 0.05:
                continue
            note = (
                f'note: {r.label} {m.upper()} engine differs from the prediction by up to '
                f'{100 * off:.0f} %'
            )
            tau = r.margins[m].tau_s
            if tau > 0.02 * r.engine_duration_s:
                # a lightly damped pole needs many tau to reach its stationary variance
                note += (
                    f': its slowest pole has tau = {tau:.3g} s, not short against '
                    f'{r.engine_duration_s:g} s runs (not yet stationary)'
                )
            lines.append(note)
    lines += ['', result.conclusion]
    return '\n'.join(lines)
