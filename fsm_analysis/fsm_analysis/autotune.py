"""Robust auto-tuning: minimise the predicted error RMS subject to worst-case robustness bounds.

The objective is the frequency-domain prediction of `prediction` (S_e = |H_de|^2 S_d +
|H_ne|^2 S_n on the exact discrete loop), on the nominal plant, under a disturbance spectrum
(the scenario's vibration profile, another profile, or the base acceleration of a bag). The
constraints are Ms <= bound (and optionally gain / phase margins) on every plant of a set:
the nominal plant, the corners of an `montecarlo.Uncertainty` (gain, damping, stiffness,
extra mode frequency and zeta), each at command latency -1, 0, +1 sample, and `variants`
plants sampled from it (`montecarlo.sample_variant`). A plant whose closed loop is unstable
violates every bound.

Speed: the plants' frequency responses are computed once; one evaluation linearizes the law
(`fsm_control.lti.linearize`), takes its response on the prediction grid and forms every
loop gain L = -(K_y P_yu + K_v P_vu) and the nominal closed-loop transfers from them, plus one
eigenvalue check per plant. The grid is `prediction.frequency_grid` without f = 0 (0.05 Hz
steps to 300 Hz, 1 Hz above): the noise term is its trapezoid instead of the exact H2 norm
(a relative difference of ~1e-5, tested against `prediction.predict`).

Search: log-parameters in a box around the scenario's design, a Sobol screening plus the
design itself and the add-on shrunk towards plain PID, then SLSQP from the best starts with
one constraint per plant (finite-difference gradients). DOB's integer order is an outer loop.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, signal
from scipy.stats import qmc

from fsm_analysis.cluster import Backend, InProcess
from fsm_analysis.errors import ScenarioError
from fsm_analysis.montecarlo import Uncertainty, Variant, sample_variant
from fsm_analysis.prediction import frequency_grid, mirror_accel_psd, plant_ss
from fsm_analysis.scenario import Scenario
from fsm_control import ControllerConfig, DiscreteSS, LoopAnalysis, create
from fsm_control import modes as registered_modes
from fsm_control.errors import ConfigError
from fsm_control.lti import Margins, linearize
from fsm_plant_sim import PlantConfig
from fsm_vibration import VibrationConfig
from fsm_vibration.profiles import G0

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
Values = Mapping[str, float]

#: Continuous knobs per mode (flat controller parameter names).
KNOBS: Mapping[str, tuple[str, ...]] = {
    'pid': ('pid.p', 'pid.i', 'pid.d', 'pid.d_cutoff_hz'),
    'dob': ('dob.q_cutoff_hz',),
    'arc': ('arc.k', 'arc.gamma'),
}


def knobs_of(mode: str, *, with_pid: bool = False) -> tuple[str, ...]:
    """The continuous knobs of `mode`; `with_pid`: an add-on's PID part as well (the
    gains it runs on; PID's own knobs are those already)."""
    if mode not in KNOBS:
        msg = f'unknown mode {mode!r} for tuning; available: {", ".join(KNOBS)}'
        raise ScenarioError(msg)
    own = KNOBS[mode]
    return (*own, *(k for k in KNOBS['pid'] if k not in own)) if with_pid else own


#: DOB's Q order is searched over this set (2 = the plant's relative degree).
Q_ORDERS = (2, 3, 4)
#: The box is the design value times / divided by this (clipped by `search_box`).
SPAN = 30.0
#: Slack of a satisfied constraint (log units: 1e-9 of Ms, of the margin in dB or deg).
FEASIBLE_TOL = 1e-9
#: The search's Ms is a grid maximum, which can sit a hair below the true peak that the
#: exact margins find (`lti.margins` refines it): the search keeps this much below the bound,
#: so the tuned loop meets it exactly.
MS_GRID_SLACK = 1e-4
#: Constraint value of a plant whose closed loop is unstable (a bound missed by e^1).
UNSTABLE = -1.0


# -- the disturbance --------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class DisturbanceSpectrum:
    """One-sided input-equivalent disturbance PSD [V^2/Hz] on `f_hz` (the mean over both axes
    of coupling^2 x mirror-base acceleration PSD), tones as (frequency, variance [V^2])."""

    source: str
    f_hz: FloatArray
    psd: FloatArray
    tones: tuple[tuple[float, float], ...] = ()

    @property
    def rms(self) -> float:
        """Disturbance RMS [V]."""
        return math.sqrt(float(np.trapezoid(self.psd, self.f_hz)) + sum(v for _, v in self.tones))


def _grid(dt: float) -> FloatArray:
    # f = 0 is a pole of the law's integrator; below 0.05 Hz the integrand is negligible.
    return frequency_grid(dt)[1:]


def scenario_spectrum(scenario: Scenario) -> DisturbanceSpectrum:
    """The scenario's vibration (profile, mount, tones) times its coupling, as `predict` uses."""
    f = _grid(scenario.dt)
    vib = scenario.vibration
    if scenario.condition != 'vibration' or vib is None:
        return DisturbanceSpectrum(source=f'{scenario.name} (static)', f_hz=f, psd=np.zeros_like(f))
    k2 = float(np.mean(np.asarray(scenario.plant.coupling) ** 2))
    tones = []
    for tone in vib.tones:
        amp = tone.amplitude_g * G0
        if vib.mount is not None:
            amp *= abs(complex(vib.mount.transmissibility(tone.frequency_hz)))
        tones.append((float(tone.frequency_hz), k2 * 0.5 * amp * amp))
    name = vib.profile if isinstance(vib.profile, str) else 'custom'
    return DisturbanceSpectrum(
        source=f'{scenario.name} ({name}, mount {"on" if vib.mount else "off"})',
        f_hz=f,
        psd=k2 * mirror_accel_psd(vib, f),
        tones=tuple(tones),
    )


def with_profile(scenario: Scenario, profile: str) -> Scenario:
    """The scenario under another table profile (at the profile's own level, same mount)."""
    from fsm_vibration.errors import VibrationError

    base = scenario.vibration if scenario.vibration is not None else VibrationConfig()
    vib = replace(base, profile=profile, rms_g=None)
    try:
        vib.resolved_profile()
    except VibrationError as exc:
        raise ScenarioError(str(exc)) from None
    return scenario.with_(vibration=vib, condition='vibration')


def bag_spectrum(
    path: str | Path, scenario: Scenario, *, namespace: str = 'fsm'
) -> DisturbanceSpectrum:
    """The recorded base acceleration (`<ns>/base_accel`, after the mount) by Welch, times
    the scenario's coupling per axis."""
    from fsm_bag import open_bag, read_accel
    from fsm_msgs_py.topics import BASE_ACCEL, resolve

    if not Path(path).exists():
        msg = f'no bag {str(path)!r}'
        raise ScenarioError(msg)
    topic = resolve(BASE_ACCEL.name, '/' + namespace.strip('/'))
    try:
        with open_bag(path) as bag:
            if topic not in bag.topics:
                msg = f'bag {path} has no {topic} (the base acceleration)'
                raise ScenarioError(msg)
            acc = read_accel(bag, topic)
    except ScenarioError:
        raise
    except Exception as exc:  # a corrupt or foreign file: one line, not a traceback
        msg = f'cannot read bag {path}: {exc}'
        raise ScenarioError(msg) from None
    if len(acc) < 64:
        msg = f'bag {path}: {len(acc)} samples of {topic} are too few for a spectrum'
        raise ScenarioError(msg)
    dt = float(np.median(np.diff(acc.stamp_ns))) * 1e-9
    seg = min(len(acc), 2 ** int(math.log2(max(64, len(acc) // 4))))
    fw, pw = signal.welch(acc.linear[:, :2], fs=1.0 / dt, nperseg=seg, axis=0)
    f = _grid(scenario.dt)
    k = np.asarray(scenario.plant.coupling, dtype=float)
    # Above the bag's Nyquist frequency nothing was recorded: zero, not extrapolated.
    psd = sum(k[a] ** 2 * np.interp(f, fw, pw[:, a], left=0.0, right=0.0) for a in range(2)) / 2.0
    return DisturbanceSpectrum(source=f'bag {path} ({topic})', f_hz=f, psd=np.asarray(psd))


# -- the plant set ----------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PlantSet:
    """The plants every bound must hold on (the nominal first) and their responses on the
    grid: P_yu, P_vu, P_yd, P_vd of shape (plants, frequencies)."""

    labels: tuple[str, ...]
    configs: tuple[PlantConfig, ...]
    models: tuple[DiscreteSS, ...]
    f_hz: FloatArray
    response: Mapping[str, ComplexArray]

    @staticmethod
    def build(labels: Sequence[str], configs: Sequence[PlantConfig], dt: float) -> PlantSet:
        """Discretize every plant and take its response on the grid."""
        f = _grid(dt)
        models = tuple(plant_ss(p, dt) for p in configs)
        resp: dict[str, list[ComplexArray]] = {k: [] for k in ('yu', 'vu', 'yd', 'vd')}
        for m in models:
            h = m.freqresp(f)
            for out in ('y', 'v'):
                for inp in ('u', 'd'):
                    resp[out + inp].append(
                        h[:, m.index(out, output=True), m.index(inp, output=False)]
                    )
        return PlantSet(
            labels=tuple(labels),
            configs=tuple(configs),
            models=models,
            f_hz=f,
            response={k: np.asarray(v) for k, v in resp.items()},
        )

    def __len__(self) -> int:
        return len(self.labels)


def corner_variants(uncertainty: Uncertainty) -> list[Variant]:
    """Every vertex of the set's box (noise and coupling at nominal: they move no margin)."""
    u = uncertainty
    lat = u.command_latency_samples
    mode = [(None, None)] if u.mode_hz is None else list(itertools.product(u.mode_hz, u.mode_zeta))
    out: list[Variant] = []
    for g, b1, b0, (fm, zm), dl in itertools.product(
        u.gain_error,
        u.damping_error,
        u.stiffness_error,
        mode,
        sorted({-lat, 0, lat}),
    ):
        out.append(
            Variant(
                index=-1 - len(out),
                gain_error=g,
                damping_error=b1,
                stiffness_error=b0,
                mode_hz=fm,
                mode_zeta=zm,
                latency_offset=dl,
                noise_error=0.0,
                coupling_error=0.0,
            )
        )
    return out


def _label(v: Variant, kind: str) -> str:
    mode = '' if v.mode_hz is None else f', mode {v.mode_hz:.0f} Hz z {v.mode_zeta:.3f}'
    return (
        f'{kind}: gain {100 * v.gain_error:+.0f} %, damping {100 * v.damping_error:+.0f} %, '
        f'stiffness {100 * v.stiffness_error:+.0f} %{mode}, latency {v.latency_offset:+d}'
    )


def plant_set(
    scenario: Scenario, uncertainty: Uncertainty | None, *, variants: int = 0, sample_seed: int = 0
) -> PlantSet:
    """Nominal, the set's corners at latency -1/0/+1, and `variants` sampled plants."""
    if variants < 0:
        msg = f'--variants must be >= 0, got {variants}'
        raise ScenarioError(msg)
    labels, configs = ['nominal'], [scenario.plant]
    if uncertainty is not None:
        for v in corner_variants(uncertainty):
            labels.append(_label(v, 'corner'))
            configs.append(v.plant(scenario.plant))
        for i in range(variants):
            v = sample_variant(uncertainty, i, sample_seed=sample_seed)
            labels.append(_label(v, f'variant {i}'))
            configs.append(v.plant(scenario.plant))
    return PlantSet.build(labels, configs, scenario.dt)


# -- bounds, evaluation -----------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Bounds:
    """Robustness bounds on every plant: Ms <= ms; |gain margin| >= gm_db (dB, either side:
    the add-on loops are conditionally stable); |phase margin| >= pm_deg."""

    ms: float = 2.0
    gm_db: float | None = None
    pm_deg: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ms) and self.ms > 1.0):
            msg = f'--ms must be > 1 (|S| >= 1 somewhere on every loop), got {self.ms:g}'
            raise ScenarioError(msg)
        if self.gm_db is not None and not (math.isfinite(self.gm_db) and self.gm_db > 0):
            msg = f'--gm must be > 0 dB, got {self.gm_db:g}'
            raise ScenarioError(msg)
        if self.pm_deg is not None and not (0 < self.pm_deg < 180):
            msg = f'--pm must be in (0, 180) deg, got {self.pm_deg:g}'
            raise ScenarioError(msg)

    def describe(self) -> str:
        """'Ms <= 2, GM >= 6 dB' etc."""
        parts = [f'Ms <= {self.ms:g}']
        if self.gm_db is not None:
            parts.append(f'GM >= {self.gm_db:g} dB')
        if self.pm_deg is not None:
            parts.append(f'PM >= {self.pm_deg:g} deg')
        return ', '.join(parts)


def grid_margins(loop: ComplexArray) -> tuple[FloatArray, FloatArray]:
    """|gain margin| [dB] and |phase margin| [deg] of each row of L on the grid (crossings
    interpolated linearly; inf without a crossing), as `lti.margins` defines them."""
    n = loop.shape[0]
    gm, pm = np.full(n, math.inf), np.full(n, math.inf)
    mag = np.abs(loop)
    for j in range(n):
        h, a = loop[j], mag[j]
        i = np.nonzero(np.sign(a[:-1] - 1.0) * np.sign(a[1:] - 1.0) < 0)[0]
        if i.size:
            t = (1.0 - a[i]) / (a[i + 1] - a[i])
            lc = h[i] + t * (h[i + 1] - h[i])
            pm[j] = float(np.min(np.abs(np.degrees(np.angle(-lc)))))
        im = h.imag
        i = np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]
        if i.size:
            t = -im[i] / (im[i + 1] - im[i])
            re = h[i].real + t * (h[i + 1].real - h[i].real)
            re = re[re < 0]
            if re.size:
                gm[j] = float(np.min(np.abs(20.0 * np.log10(-1.0 / re))))
    return gm, pm


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """One candidate on every plant: predicted RMS on the nominal one [rad], per plant Ms
    (grid), stability, |GM| [dB] and |PM| [deg] (nan unless a bound asks for them)."""

    rms: float
    ms: FloatArray
    stable: NDArray[np.bool_]
    gm_db: FloatArray
    pm_deg: FloatArray

    def constraints(self, bounds: Bounds) -> FloatArray:
        """>= 0 where a bound holds (log ratios; UNSTABLE where a loop is unstable)."""
        parts = [np.log(bounds.ms * (1.0 - MS_GRID_SLACK)) - np.log(self.ms)]
        if bounds.gm_db is not None:
            parts.append(np.log(np.minimum(self.gm_db, 1e3) / bounds.gm_db))
        if bounds.pm_deg is not None:
            parts.append(np.log(np.minimum(self.pm_deg, 1e3) / bounds.pm_deg))
        return np.concatenate([np.where(self.stable, p, UNSTABLE) for p in parts])

    def feasible(self, bounds: Bounds) -> bool:
        """Every bound holds on every plant."""
        return bool(np.all(self.constraints(bounds) >= -FEASIBLE_TOL))


def law_of(controller: ControllerConfig, mode: str) -> DiscreteSS:
    """The linearized law of `mode` with the controller's loop and section."""
    law = create(mode, loop=controller.loop, config=controller.section(mode), shape=(1,))
    return linearize(law)


def evaluate(
    law: DiscreteSS,
    plants: PlantSet,
    spectrum: DisturbanceSpectrum,
    noise_rms: float,
    *,
    margins: bool = False,
) -> Evaluation:
    """Predicted RMS on plant 0 and the robustness of every plant (module doc)."""
    f = plants.f_hz
    if spectrum.f_hz.shape != f.shape or not np.array_equal(spectrum.f_hz, f):
        msg = 'the disturbance spectrum and the plant set use different grids'
        raise ScenarioError(msg)
    k = law.freqresp(f)
    ky = k[:, 0, law.index('y', output=False)]
    kv = k[:, 0, law.index('v', output=False)] if 'v' in law.inputs else np.zeros_like(ky)
    r = plants.response
    loop = -(ky[None] * r['yu'] + kv[None] * r['vu'])
    ret = 1.0 + loop
    ms = np.max(1.0 / np.abs(ret), axis=1)
    stable = np.array([LoopAnalysis(law, m).stable for m in plants.models], dtype=bool)
    # Nominal closed loop from the responses (u = K_y (y + n) + K_v v): the algebra of
    # LoopAnalysis.closed in the frequency domain.
    pyu, pyd, pvd = r['yu'][0], r['yd'][0], r['vd'][0]
    h_de = -(pyu * (ky * pyd + kv * pvd) / ret[0] + pyd)
    h_ne = -(pyu * ky / ret[0] + 1.0)
    dt = law.dt
    noise_var = noise_rms**2 * 2.0 * dt * float(np.trapezoid(np.abs(h_ne) ** 2, f))
    dist_var = float(np.trapezoid(np.abs(h_de) ** 2 * spectrum.psd, f))
    if spectrum.tones:
        tf = np.array([t[0] for t in spectrum.tones])
        an = LoopAnalysis(law, plants.models[0])
        gains = np.abs(an.disturbance_to_error(tf))
        dist_var += float(np.sum(gains**2 * np.array([t[1] for t in spectrum.tones])))
    rms = math.sqrt(noise_var + dist_var) if stable[0] else math.inf
    if margins:
        gm, pm = grid_margins(loop)
    else:
        gm = pm = np.full(len(plants), math.nan)
    return Evaluation(rms=rms, ms=ms, stable=stable, gm_db=gm, pm_deg=pm)


# -- the search -------------------------------------------------------------------------


def design_values(
    controller: ControllerConfig, mode: str, knobs: Sequence[str]
) -> dict[str, float]:
    """Current values of `knobs` in the controller config."""
    out = {}
    for name in knobs:
        head, _, field_name = name.partition('.')
        cfg = controller.loop.pid if head == 'pid' else controller.section(head)
        out[name] = float(getattr(cfg, field_name))
    return out


def search_box(name: str, value: float, dt: float) -> tuple[float, float]:
    lo, hi = value / SPAN, value * SPAN
    if name in ('pid.d_cutoff_hz', 'dob.q_cutoff_hz'):
        hi = min(hi, 0.9 * 0.5 / dt)  # a filter near Nyquist is no filter
    return lo, hi


@dataclass(frozen=True, kw_only=True)
class Candidate:
    """A point of the search: the flat values it sets and its evaluation."""

    values: Mapping[str, float | int]
    evaluation: Evaluation


@dataclass(frozen=True, kw_only=True)
class Problem:
    """Everything one tuning needs."""

    scenario: Scenario
    mode: str
    bounds: Bounds
    spectrum: DisturbanceSpectrum
    plants: PlantSet
    #: Continuous knobs (default: every knob of the mode, KNOBS).
    knobs: tuple[str, ...] = ()
    #: DOB's Q orders to search (ignored by the other modes).
    q_orders: tuple[int, ...] = Q_ORDERS
    starts: int = 3
    screen: int = 16
    seed: int = 0
    margins: bool = False

    def __post_init__(self) -> None:
        known = registered_modes()
        if self.mode not in KNOBS:
            have = ', '.join(m for m in KNOBS if m in known)
            msg = f'unknown mode {self.mode!r} for tuning; available: {have}'
            raise ScenarioError(msg)
        if not self.knobs:
            object.__setattr__(self, 'knobs', KNOBS[self.mode])
        if self.starts < 1 or self.screen < 0:
            msg = f'need starts >= 1 and screen >= 0, got {self.starts}, {self.screen}'
            raise ScenarioError(msg)
        object.__setattr__(
            self, 'margins', self.bounds.gm_db is not None or self.bounds.pm_deg is not None
        )

    def controller(self, values: Values) -> ControllerConfig:
        """The scenario's controller with `values` set (and the mode)."""
        return self.scenario.controller.with_updates({'mode': self.mode, **values})

    def evaluate(self, values: Values) -> Evaluation:
        """The candidate on every plant (`evaluate`)."""
        law = law_of(self.controller(values), self.mode)
        return evaluate(
            law,
            self.plants,
            self.spectrum,
            self.scenario.plant.sensor.noise_rms,
            margins=self.margins,
        )


@dataclass(frozen=True, kw_only=True)
class _Space:
    """The search space of one setting of the discrete knobs (log-scaled continuous knobs)."""

    problem: Problem
    fixed: Mapping[str, float | int]
    names: tuple[str, ...]
    lo: FloatArray
    hi: FloatArray

    @staticmethod
    def of(problem: Problem, fixed: Mapping[str, float | int]) -> tuple[_Space, FloatArray]:
        """The space and the rule-based design's point in it."""
        dt = problem.scenario.dt
        design = design_values(problem.scenario.controller, problem.mode, problem.knobs)
        names = tuple(problem.knobs)
        x0 = np.array([math.log(design[n]) for n in names])
        box = [tuple(math.log(v) for v in search_box(n, design[n], dt)) for n in names]
        lo = np.array([b[0] for b in box])
        hi = np.array([b[1] for b in box])
        return _Space(problem=problem, fixed=dict(fixed), names=names, lo=lo, hi=hi), x0


class _Evaluator:
    """Evaluations of points of a space, each computed once."""

    def __init__(self, space: _Space) -> None:
        self.space = space
        self.cache: dict[tuple[float, ...], Candidate] = {}

    def at(self, x: FloatArray) -> Candidate:
        sp = self.space
        x = np.clip(np.asarray(x, dtype=float), sp.lo, sp.hi)
        key = tuple(x.tolist())
        if key not in self.cache:
            values: dict[str, float | int] = {
                n: math.exp(float(v)) for n, v in zip(sp.names, x, strict=True)
            }
            values.update(sp.fixed)
            try:
                ev = sp.problem.evaluate(values)
            except ConfigError:  # a knob outside what the law accepts
                n = len(sp.problem.plants)
                bad = np.full(n, math.inf)
                ev = Evaluation(
                    rms=math.inf, ms=bad, stable=np.zeros(n, bool), gm_db=bad, pm_deg=bad
                )
            self.cache[key] = Candidate(values=values, evaluation=ev)
        return self.cache[key]

    def objective(self, x: FloatArray) -> float:
        rms = self.at(x).evaluation.rms
        return math.log(rms) if math.isfinite(rms) else 10.0

    def violation(self, x: FloatArray) -> float:
        # every unstable plant counts: the least violated point has the fewest
        return _violation(self.at(x).evaluation, self.space.problem.bounds)


@dataclass(frozen=True, kw_only=True)
class StartTask:
    """One SLSQP search from one start (the unit of work of `tune` on a backend; the search
    space, with the plant set, goes to each worker once)."""

    start: tuple[float, ...]


@dataclass(frozen=True, kw_only=True)
class StartResult:
    """Where a search ended, and how many points it evaluated."""

    final: tuple[float, ...]
    evaluations: int


def run_start(sp: _Space, task: StartTask) -> StartResult:
    """Run one SLSQP search in `sp` (wherever the backend puts it)."""
    ev = _Evaluator(sp)
    res = optimize.minimize(
        ev.objective,
        np.array(task.start),
        method='SLSQP',
        bounds=list(zip(sp.lo, sp.hi, strict=True)),
        constraints=[
            {'type': 'ineq', 'fun': lambda x: ev.at(x).evaluation.constraints(sp.problem.bounds)}
        ],
        options={'maxiter': 60, 'ftol': 1e-9},
    )
    final = np.clip(res.x, sp.lo, sp.hi)
    return StartResult(final=tuple(final.tolist()), evaluations=len(ev.cache))


def _search(
    problem: Problem, fixed: Mapping[str, float | int], backend: Backend
) -> tuple[Candidate, Candidate, int]:
    """(best feasible, else least violated; least violated; evaluations) for one setting of
    the discrete knobs. The screening runs here; the SLSQP starts go to `backend` (the same
    searches wherever they run, so the same result)."""
    space, x0 = _Space.of(problem, fixed)
    ev = _Evaluator(space)
    lo, hi = space.lo, space.hi
    points = [x0]
    n_sub = 0
    warm: list[FloatArray] = []
    own = KNOBS[problem.mode]
    if set(problem.knobs) > set(own):
        # More knobs than the mode's own (an add-on with its PID part): the optimum of the
        # own knobs alone is one more start, so the larger search ends no worse than it.
        sub, _, n_sub = _search(replace(problem, knobs=own), fixed, backend)
        if sub.evaluation.feasible(problem.bounds):
            w = x0.copy()
            for i, name in enumerate(space.names):
                if name in own:
                    w[i] = math.log(float(sub.values[name]))
            warm.append(np.clip(w, lo, hi))
    # The add-on shrunk towards plain PID (feasible whenever the PID loop is).
    if problem.mode in ('dob', 'arc'):
        points += [x0 + math.log(s) for s in (0.5, 0.25, 0.1)]
    if problem.screen:
        m = math.ceil(math.log2(problem.screen))  # Sobol' points come in powers of 2
        sob = qmc.Sobol(d=len(space.names), seed=problem.seed).random_base2(m)[: problem.screen]
        points += [lo + s * (hi - lo) for s in sob]
    points = [np.clip(p, lo, hi) for p in points]
    feas = [p for p in points if ev.violation(p) <= FEASIBLE_TOL]
    feas.sort(key=ev.objective)
    starts = feas[: problem.starts]
    if not starts:
        starts = sorted(points, key=ev.violation)[: problem.starts]
    starts += warm
    tasks = [StartTask(start=tuple(s.tolist())) for s in starts]
    results = backend.map_with(run_start, space, tasks)
    finals: list[FloatArray] = []
    for s, r in zip(starts, results, strict=True):
        finals += [np.array(r.final), s]
    ok = [p for p in finals if ev.violation(p) <= FEASIBLE_TOL]
    best = min(ok, key=ev.objective) if ok else None
    least = min(finals + points, key=ev.violation)
    n_eval = n_sub + len(ev.cache) + sum(r.evaluations for r in results)
    return (ev.at(best) if best is not None else ev.at(least)), ev.at(least), n_eval


@dataclass(frozen=True, kw_only=True)
class Assessment:
    """A design on the plant set: exact margins of the nominal loop and of the worst plant,
    the predicted RMS [rad] under the tuning's disturbance."""

    values: Mapping[str, float | int]
    predicted_rms: float
    nominal: Margins
    worst_ms: float
    worst_ms_plant: str
    worst_gm_db: float
    worst_pm_deg: float
    stable: bool


def margin_db(gm: float) -> float:
    return abs(20.0 * math.log10(gm)) if math.isfinite(gm) and gm > 0 else math.inf


def assess(problem: Problem, values: Values) -> Assessment:
    """Exact margins (`LoopAnalysis.margins`) on the nominal plant and on the worst plants."""
    law = law_of(problem.controller(values), problem.mode)
    ev = evaluate(
        law,
        problem.plants,
        problem.spectrum,
        problem.scenario.plant.sensor.noise_rms,
        margins=True,
    )
    if not ev.stable.all():
        j = int(np.argmin(ev.stable))
        return Assessment(
            values=dict(values),
            predicted_rms=ev.rms,
            nominal=LoopAnalysis(law, problem.plants.models[0]).margins(),
            worst_ms=math.inf,
            worst_ms_plant=problem.plants.labels[j],
            worst_gm_db=0.0,
            worst_pm_deg=0.0,
            stable=False,
        )
    exact = {
        j: LoopAnalysis(law, problem.plants.models[j]).margins()
        for j in {0, int(np.argmax(ev.ms)), int(np.argmin(ev.gm_db)), int(np.argmin(ev.pm_deg))}
    }
    j_ms = max(exact, key=lambda j: exact[j].ms)
    return Assessment(
        values=dict(values),
        predicted_rms=ev.rms,
        nominal=exact[0],
        worst_ms=max(float(np.max(ev.ms)), exact[j_ms].ms),
        worst_ms_plant=problem.plants.labels[int(np.argmax(ev.ms))],
        worst_gm_db=min(
            [float(np.min(ev.gm_db))] + [margin_db(m.gain_margin) for m in exact.values()]
        ),
        worst_pm_deg=min(
            [float(np.min(ev.pm_deg))] + [abs(m.phase_margin_deg) for m in exact.values()]
        ),
        stable=True,
    )


@dataclass(frozen=True, kw_only=True)
class TuneResult:
    """The tuned values (every knob of the mode, discrete ones included, and the rule-set
    ones such as ARC's bounds), with the rule-based design beside them."""

    mode: str
    bounds: Bounds
    values: Mapping[str, float | int]
    tuned: Assessment
    design: Assessment
    plants: int
    evaluations: int


def arc_bounds(controller: ControllerConfig) -> dict[str, float]:
    """ARC's projection bounds: +/- the command limit (rule 4 of fsm_control.tuning). They
    only act when dhat reaches them, so they do not enter the linear prediction; no larger
    disturbance can be rejected by a saturating command anyway."""
    lim = controller.loop.command_limit
    return {'arc.d_min': -lim, 'arc.d_max': lim}


def tune(
    problem: Problem,
    *,
    progress: Callable[[str], None] | None = None,
    backend: Backend | None = None,
) -> TuneResult:
    """Minimise the predicted RMS subject to the bounds on every plant (module doc); the
    SLSQP searches run on `backend` (in-process by default, or a Dask cluster)."""
    run_on = backend if backend is not None else InProcess()
    fixed_sets: list[dict[str, float | int]] = [{}]
    if problem.mode == 'dob':
        fixed_sets = [{'dob.q_order': q} for q in problem.q_orders]
    evaluations = 0
    best: Candidate | None = None
    least: Candidate | None = None
    for fixed in fixed_sets:
        found, worst, n_eval = _search(problem, fixed, run_on)
        evaluations += n_eval
        if progress is not None:
            tag = ', '.join(f'{k} = {v}' for k, v in fixed.items()) or problem.mode
            status = (
                f'RMS {found.evaluation.rms * 1e6:.3f} urad'
                if found.evaluation.feasible(problem.bounds)
                else 'infeasible'
            )
            progress(f'{tag}: {status}')
        if found.evaluation.feasible(problem.bounds) and (
            best is None or found.evaluation.rms < best.evaluation.rms
        ):
            best = found
        if least is None or _violation(worst.evaluation, problem.bounds) < _violation(
            least.evaluation, problem.bounds
        ):
            least = worst
    if best is None:
        assert least is not None
        raise ScenarioError(_infeasible(problem, least.evaluation))
    values = dict(best.values)
    if problem.mode == 'arc':
        values.update(arc_bounds(problem.scenario.controller))
    names = list(problem.knobs) + [k for k in values if k not in problem.knobs]
    design = design_values(problem.scenario.controller, problem.mode, names)
    return TuneResult(
        mode=problem.mode,
        bounds=problem.bounds,
        values=values,
        tuned=assess(problem, values),
        design=assess(problem, design),
        plants=len(problem.plants),
        evaluations=evaluations,
    )


def _violation(ev: Evaluation, bounds: Bounds) -> float:
    return float(max(0.0, -np.min(ev.constraints(bounds)))) + float(np.sum(~ev.stable))


def _infeasible(problem: Problem, ev: Evaluation) -> str:
    b = problem.bounds
    n = len(problem.plants)
    where = f'{problem.mode} on {n} plant(s)'
    if not ev.stable.all():
        bad = np.nonzero(~ev.stable)[0]
        return (
            f'cannot meet {b.describe()} for {where}: no setting found keeps every loop stable '
            f'(at best {bad.size} unstable, e.g. {problem.plants.labels[int(bad[0])]})'
        )
    c = ev.constraints(b)
    missed = []
    if np.min(c[:n]) < -FEASIBLE_TOL:
        missed.append(f'Ms <= {b.ms:g} (best worst-case Ms {float(np.max(ev.ms)):.3f})')
    k = n
    if b.gm_db is not None:
        if np.min(c[k : k + n]) < -FEASIBLE_TOL:
            missed.append(f'GM >= {b.gm_db:g} dB (best {float(np.min(ev.gm_db)):.2f} dB)')
        k += n
    if b.pm_deg is not None and np.min(c[k : k + n]) < -FEASIBLE_TOL:
        missed.append(f'PM >= {b.pm_deg:g} deg (best {float(np.min(ev.pm_deg)):.1f} deg)')
    return f'cannot meet {" and ".join(missed) or b.describe()} for {where}'


def params(result: TuneResult, scenario: Scenario) -> dict[str, Any]:
    """The controller's parameters of a tuned design: the mode, every tuned value and, for an
    add-on, the PID gains it was tuned with (the loop it assumes)."""
    out: dict[str, Any] = {'mode': result.mode}
    if result.mode != 'pid':
        out |= design_values(scenario.controller, 'pid', KNOBS['pid'])
    for name, value in result.values.items():
        out[name] = int(value) if name == 'dob.q_order' else float(value)
    return out
