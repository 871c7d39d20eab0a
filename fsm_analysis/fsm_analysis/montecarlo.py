"""Monte Carlo robustness: every mode on N sampled plants of an uncertainty set.

An `Uncertainty` is a set of true plants around a scenario's (paper-vibration's): relative
gain, damping and stiffness errors, an optional extra structural mode (frequency and zeta),
a command latency of +/- `command_latency_samples` samples, and relative spreads of the
sensor noise and of the coupling. Each variant is drawn uniformly from its own generator,
`SeedSequence([sample_seed, STREAM, index])`, so variant i is the same in any run, any
chunking and on any machine.

A run is variants x seeds lanes (lane = variant * n_seeds + seed index, the seed picks the
vibration and noise realization, shared by every variant: common random numbers). Lanes run
in chunks through `engine.run_lanes` with one true plant per lane (keeping only per-lane
statistics, `LaneStats`); the chunks go to a
`cluster.Backend` (in-process or Dask) and are the same on every backend, so the results are.

Per mode it reports the fraction of variants stable in the time domain, the RMS error after
settling (p50/p95/p99/max over the stable variants, urad; a variant's RMS is the mean over
its seeds and both axes, as in the paper's tables) and the worst-case Ms of the linearized
loops (`prediction.loop_analysis`), whose eigenvalues give the independent stability check.

Time-domain stability of a lane (the error of the last quarter of the record, Q4, against
the quarter before it, Q3): every sample finite, the command never at its limit in Q4 (a
diverging loop ends in saturation), RMS(Q4) <= GROWTH x RMS(Q3) (a diverging loop that
has not saturated yet grows) and RMS(Q4) < BOUND_RAD. A variant is stable when all its lanes
are. A loop whose poles sit within a hair of the unit circle grows too slowly to be told
apart in a short run; the eigenvalue check has no such limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsm_analysis import paper
from fsm_analysis.cluster import Backend, InProcess
from fsm_analysis.engine import run_lanes, vibration_disturbance
from fsm_analysis.errors import ScenarioError
from fsm_analysis.experiment import URAD, with_duration
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.scenario import Scenario, load_scenario, read_mapping
from fsm_control import modes as registered_modes
from fsm_plant_sim import PlantConfig, Resonance
from fsm_vibration import Coupling

FloatArray = NDArray[np.float64]
Span = tuple[float, float]

#: Stream id that separates the variant draws of a seed from its other uses.
STREAM = 0x6D6F6E74
#: Growth of the error RMS from Q3 to Q4 that marks a diverging lane.
GROWTH = 10.0
#: Error RMS [rad] no stable loop of the suite comes near (a catch-all for huge errors).
BOUND_RAD = 1e-2
#: Base scenario and default uncertainty set.
BASE_SCENARIO = 'paper-vibration'
DEFAULT_UNCERTAINTY = 'model-error'
#: Derived from a scenario: its structural mode's frequency +/- 10 %, zeta x [0.5, 2].
MODE_SPAN = 0.1
ZETA_SPAN = (0.5, 2.0)
#: Spreads a scenario does not define: noise and coupling +/- 20 %, latency +/- 1 sample.
DEFAULT_SPREAD: Span = (-0.2, 0.2)
DEFAULT_LATENCY = 1
DEFAULT_CHUNK = 2000


def _span(name: str, value: object, *, above: float | None = None) -> Span:
    try:
        lo, hi = (float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        msg = f'uncertainty {name} must be a range [lo, hi], got {value!r}'
        raise ScenarioError(msg) from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        msg = f'uncertainty {name} must be finite, got [{lo}, {hi}]'
        raise ScenarioError(msg)
    if lo > hi:
        msg = f'uncertainty {name} is inverted: [{lo}, {hi}] (need lo <= hi)'
        raise ScenarioError(msg)
    if above is not None and lo <= above:
        msg = f'uncertainty {name} must stay above {above:g}, got [{lo}, {hi}]'
        raise ScenarioError(msg)
    return lo, hi


@dataclass(frozen=True, kw_only=True)
class Uncertainty:
    """Ranges of the true plant (uniform draws). Errors are relative, applied on top of the
    base plant's: gain_error 0.2 is 20 % more gain. Defaults: the `model-error` scenario's
    magnitudes as ranges (see `from_scenario`)."""

    name: str = DEFAULT_UNCERTAINTY
    gain_error: Span = (-0.2, 0.2)
    damping_error: Span = (-0.3, 0.3)
    stiffness_error: Span = (-0.1, 0.1)
    #: Extra structural mode in series (None: no mode).
    mode_hz: Span | None = (810.0, 990.0)
    mode_zeta: Span = (0.01, 0.04)
    #: Command latency spread: the base's value +/- this many samples (never below 0).
    command_latency_samples: int = DEFAULT_LATENCY
    noise_error: Span = DEFAULT_SPREAD
    coupling_error: Span = DEFAULT_SPREAD

    def __post_init__(self) -> None:
        for name in ('gain_error', 'damping_error', 'stiffness_error'):
            object.__setattr__(self, name, _span(name, getattr(self, name), above=-1.0))
        for name in ('noise_error', 'coupling_error'):
            object.__setattr__(self, name, _span(name, getattr(self, name), above=-1.0))
        if self.mode_hz is not None:
            object.__setattr__(self, 'mode_hz', _span('mode_hz', self.mode_hz, above=0.0))
        object.__setattr__(self, 'mode_zeta', _span('mode_zeta', self.mode_zeta, above=0.0))
        lat = self.command_latency_samples
        if isinstance(lat, bool) or not isinstance(lat, int) or lat < 0:
            msg = f'uncertainty command_latency_samples must be an integer >= 0, got {lat!r}'
            raise ScenarioError(msg)

    @staticmethod
    def from_scenario(scenario: Scenario) -> Uncertainty:
        """The scenario's plant errors as symmetric ranges (+/- |error|), its first
        structural mode +/- 10 % (zeta x [0.5, 2]), the default latency/noise/coupling spread."""
        p = scenario.plant

        def sym(v: float) -> Span:
            return -abs(v), abs(v)

        mode_hz: Span | None = None
        zeta: Span = Uncertainty.mode_zeta
        if p.resonances:
            r = p.resonances[0]
            mode_hz = (r.f_hz * (1 - MODE_SPAN), r.f_hz * (1 + MODE_SPAN))
            zeta = (r.zeta * ZETA_SPAN[0], r.zeta * ZETA_SPAN[1])
        return Uncertainty(
            name=scenario.name,
            gain_error=sym(p.gain_error),
            damping_error=sym(p.damping_error),
            stiffness_error=sym(p.stiffness_error),
            mode_hz=mode_hz,
            mode_zeta=zeta,
        )

    def as_dict(self) -> dict[str, Any]:
        """The file format (see `load_uncertainty`)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def load_uncertainty(name_or_path: str | Path) -> Uncertainty:
    """A bundled scenario by name (`Uncertainty.from_scenario`) or an uncertainty YAML file:
    a mapping with any of the fields of `Uncertainty` (ranges as [lo, hi], `mode_hz: null`
    for no extra mode); the others keep their defaults."""
    path = Path(name_or_path)
    if not path.suffix:
        return Uncertainty.from_scenario(load_scenario(str(name_or_path)))
    if not path.is_file():
        msg = f'no uncertainty file {str(path)!r}'
        raise ScenarioError(msg)
    data = read_mapping(path, 'an uncertainty file')
    known = {f.name for f in fields(Uncertainty)}
    unknown = set(data) - known
    if unknown:
        msg = f'{path}: unknown key(s) {", ".join(sorted(map(str, unknown)))}; known: {", ".join(sorted(known))}'
        raise ScenarioError(msg)
    data.setdefault('name', path.stem)
    try:
        return Uncertainty(**data)
    except ScenarioError as exc:
        msg = f'{path}: {exc}'
        raise ScenarioError(msg) from exc


@dataclass(frozen=True, kw_only=True)
class Variant:
    """One sampled plant (relative errors, the extra mode, the latency offset)."""

    index: int
    gain_error: float
    damping_error: float
    stiffness_error: float
    mode_hz: float | None
    mode_zeta: float | None
    latency_offset: int
    noise_error: float
    coupling_error: float

    def plant(self, base: PlantConfig) -> PlantConfig:
        """The base plant with this variant's errors on top."""
        modes = base.resonances
        if self.mode_hz is not None and self.mode_zeta is not None:
            modes = (*modes, Resonance(f_hz=self.mode_hz, zeta=self.mode_zeta))
        scale = 1.0 + self.coupling_error
        return replace(
            base,
            gain_error=(1.0 + base.gain_error) * (1.0 + self.gain_error) - 1.0,
            damping_error=(1.0 + base.damping_error) * (1.0 + self.damping_error) - 1.0,
            stiffness_error=(1.0 + base.stiffness_error) * (1.0 + self.stiffness_error) - 1.0,
            resonances=modes,
            command_latency_samples=max(0, base.command_latency_samples + self.latency_offset),
            sensor=replace(base.sensor, noise_rms=base.sensor.noise_rms * (1.0 + self.noise_error)),
            coupling=(base.coupling[0] * scale, base.coupling[1] * scale),
        )


def sample_variant(uncertainty: Uncertainty, index: int, *, sample_seed: int = 0) -> Variant:
    """Variant `index` of the set: always 8 uniform draws in a fixed order."""
    u = np.random.default_rng(np.random.SeedSequence([sample_seed, STREAM, index])).random(8)
    unc = uncertainty

    def at(span: Span, x: float) -> float:
        return span[0] + (span[1] - span[0]) * float(x)

    lat = unc.command_latency_samples
    return Variant(
        index=index,
        gain_error=at(unc.gain_error, u[0]),
        damping_error=at(unc.damping_error, u[1]),
        stiffness_error=at(unc.stiffness_error, u[2]),
        mode_hz=None if unc.mode_hz is None else at(unc.mode_hz, u[3]),
        mode_zeta=None if unc.mode_hz is None else at(unc.mode_zeta, u[4]),
        latency_offset=min(lat, int(u[5] * (2 * lat + 1)) - lat),
        noise_error=at(unc.noise_error, u[6]),
        coupling_error=at(unc.coupling_error, u[7]),
    )


@dataclass(frozen=True, kw_only=True)
class Settings:
    """What a run covers."""

    variants: int
    seeds: tuple[int, ...] = (0,)
    duration_s: float = 2.0
    modes: tuple[str, ...] = paper.MODES
    #: Lanes per chunk (the unit of work of every backend).
    chunk: int = DEFAULT_CHUNK
    sample_seed: int = 0
    #: Linearized loops of every variant (eigenvalues, Ms); off: time domain only.
    margins: bool = True

    def __post_init__(self) -> None:
        checks = (
            (self.variants >= 1, f'--variants must be >= 1, got {self.variants}'),
            (len(self.seeds) >= 1, 'need at least one seed'),
            (all(s >= 0 for s in self.seeds), f'seeds must be >= 0, got {self.seeds}'),
            (self.chunk >= 1, f'--chunk must be >= 1 lane, got {self.chunk}'),
            (self.sample_seed >= 0, f'the sample seed must be >= 0, got {self.sample_seed}'),
            (
                math.isfinite(self.duration_s) and self.duration_s > 0,
                f'--duration must be > 0 s, got {self.duration_s}',
            ),
            (len(self.modes) >= 1, 'need at least one mode'),
        )
        for ok, msg in checks:
            if not ok:
                raise ScenarioError(msg)
        known = registered_modes()
        for m in self.modes:
            if m not in known:
                msg = f'unknown mode {m!r}; available: {", ".join(known)}'
                raise ScenarioError(msg)

    @property
    def lanes(self) -> int:
        """Lanes per mode (variants x seeds)."""
        return self.variants * len(self.seeds)


@dataclass(frozen=True, kw_only=True)
class ChunkTask:
    """Lanes [start, stop) of one mode: everything a worker needs (picklable)."""

    scenario: Scenario
    uncertainty: Uncertainty
    mode: str
    seeds: tuple[int, ...]
    sample_seed: int
    start: int
    stop: int
    margins: bool


@dataclass(frozen=True, kw_only=True)
class ChunkResult:
    """Per lane: RMS per axis [rad] and time-domain stability; per variant whose first lane
    is in the chunk: eigenvalue stability and Ms (nan when unstable)."""

    mode: str
    start: int
    stop: int
    rms: FloatArray
    bounded: NDArray[np.bool_]
    variants: tuple[int, ...]
    eigen_stable: tuple[bool, ...]
    ms: tuple[float, ...]


def bounded_lanes(error: FloatArray, command: FloatArray, limit: float) -> NDArray[np.bool_]:
    """Time-domain stability of each lane of (samples, lanes, axes) records (module doc)."""
    n = error.shape[0]
    q = n // 4
    finite = np.isfinite(error).all(axis=(0, 2)) & np.isfinite(command).all(axis=(0, 2))
    e = np.where(np.isfinite(error), error, 0.0)
    q3 = np.sqrt(np.mean(e[n - 2 * q : n - q] ** 2, axis=(0, 2)))
    q4 = np.sqrt(np.mean(e[n - q :] ** 2, axis=(0, 2)))
    saturated = (np.abs(command[n - q :]) >= limit * (1 - 1e-12)).any(axis=(0, 2))
    ok = finite & ~saturated & (q4 <= GROWTH * q3) & (q4 < BOUND_RAD)
    return np.asarray(ok, dtype=np.bool_)


class LaneStats:
    """A `engine.Sink` that keeps only what a chunk reports (RMS after settling per lane
    and axis, and the time-domain stability of each lane, as `bounded_lanes` of the whole
    record), so a chunk of many lanes needs no trace (8 floats per lane, axis and sample)."""

    def __init__(self, *, n_steps: int, n_settle: int, lanes: int, axes: int, limit: float) -> None:
        self.n_settle = n_settle
        self.samples = n_steps - n_settle
        q = self.samples // 4
        self.q = q
        self.q3_start = n_steps - 2 * q
        self.q4_start = n_steps - q
        self.limit = limit
        self.sumsq = np.zeros((lanes, axes))
        self.q3 = np.zeros(lanes)
        self.q4 = np.zeros(lanes)
        self.finite = np.ones(lanes, dtype=np.bool_)
        self.saturated = np.zeros(lanes, dtype=np.bool_)
        self.axes = axes

    def sample(
        self,
        k: int,
        *,
        reference: FloatArray,
        measured: FloatArray,
        command: FloatArray,
        **_: Any,
    ) -> None:
        """Accumulate sample k (the samples before `n_settle` do not count): a block of one."""
        self.block(k, reference=reference[None], measured=measured[None], command=command[None])

    def block(
        self,
        k0: int,
        *,
        reference: FloatArray,
        measured: FloatArray,
        command: FloatArray,
        **_: Any,
    ) -> None:
        """Accumulate samples k0, k0 + 1, ... at once (the compiled engine's delivery), in
        numba (`_kernel.lane_stats`): numpy's temporaries over a block cost as much as a
        third of the engine's own time."""
        from fsm_analysis import _kernel

        start = max(0, self.n_settle - k0)
        if start >= len(measured):
            return
        ref, meas, cmd = (
            np.ascontiguousarray(a.transpose(1, 2, 0)) for a in (reference, measured, command)
        )
        _kernel.lane_stats(
            k0,
            start,
            ref,
            meas,
            cmd,
            self.q3_start,
            self.q4_start,
            self.limit * (1 - 1e-12),
            self.sumsq,
            self.q3,
            self.q4,
            self.finite,
            self.saturated,
        )

    @property
    def rms(self) -> FloatArray:
        """RMS error after settling per lane and axis [rad] (nan/inf for a lane that blew up)."""
        with np.errstate(over='ignore', invalid='ignore'):
            out: FloatArray = np.sqrt(self.sumsq / self.samples)
        return out

    @property
    def bounded(self) -> NDArray[np.bool_]:
        """Time-domain stability of each lane (the module doc's rule)."""
        n = max(self.q * self.axes, 1)
        q3, q4 = np.sqrt(self.q3 / n), np.sqrt(self.q4 / n)
        ok = self.finite & ~self.saturated & (q4 <= GROWTH * q3) & (q4 < BOUND_RAD)
        return np.asarray(ok, dtype=np.bool_)


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Simulate one chunk (runs wherever the backend puts it)."""
    sc = task.scenario
    n_seeds = len(task.seeds)
    lanes = range(task.start, task.stop)
    variants = {
        v: sample_variant(task.uncertainty, v, sample_seed=task.sample_seed)
        for v in sorted({lane // n_seeds for lane in lanes})
    }
    plants = [variants[lane // n_seeds].plant(sc.plant) for lane in lanes]
    lane_seeds = [task.seeds[lane % n_seeds] for lane in lanes]
    n = sc.n_steps
    if sc.condition == 'vibration' and sc.vibration is not None:
        # The base acceleration once per seed (unit coupling), then each lane's own coupling.
        used = sorted(set(lane_seeds))
        accel = vibration_disturbance(
            sc.vibration, Coupling(gain=(1.0, 1.0)), dt=sc.dt, n_steps=n, seeds=used
        )
        cols = [used.index(s) for s in lane_seeds]
        disturbance = accel[:, cols, :] * np.array([p.coupling for p in plants])[None]
    else:
        disturbance = np.zeros((n, len(lanes), 2))
    stats = LaneStats(
        n_steps=n,
        n_settle=sc.n_settle,
        lanes=len(lanes),
        axes=2,
        limit=sc.plant.command_limit,
    )
    run_lanes(
        controller=replace(sc.controller, mode=task.mode),
        plant=sc.plant,
        n_steps=n,
        seeds=lane_seeds,
        disturbance=disturbance,
        lane_plants=plants,
        sink=stats,
    )
    rms, bounded = stats.rms, stats.bounded
    first = [v for v in variants if v * n_seeds in lanes] if task.margins else []
    stable: list[bool] = []
    ms: list[float] = []
    for v in first:
        an = loop_analysis(sc.with_(plant=variants[v].plant(sc.plant)), task.mode)
        stable.append(bool(an.stable))
        ms.append(float(an.margins().ms) if an.stable else math.nan)
    return ChunkResult(
        mode=task.mode,
        start=task.start,
        stop=task.stop,
        rms=np.asarray(rms, dtype=float),
        bounded=bounded,
        variants=tuple(first),
        eigen_stable=tuple(stable),
        ms=tuple(ms),
    )


@dataclass(frozen=True, kw_only=True)
class ModeSummary:
    """One mode over every variant. RMS in urad."""

    mode: str
    #: Per variant: RMS [urad] (mean over seeds and axes; nan if unstable), stability.
    rms: FloatArray
    stable: NDArray[np.bool_]
    #: Per variant from the linear loop (empty without margins); Ms nan when unstable.
    eigen_stable: NDArray[np.bool_]
    ms: FloatArray

    @property
    def stable_fraction(self) -> float:
        """Fraction of variants stable in the time domain."""
        return float(np.mean(self.stable))

    @property
    def eigen_stable_fraction(self) -> float | None:
        """Fraction of variants whose linear loop has every pole inside the unit circle."""
        return float(np.mean(self.eigen_stable)) if self.eigen_stable.size else None

    def percentile(self, q: float) -> float:
        """RMS percentile over the stable variants [urad] (nan if none is stable)."""
        ok = self.rms[self.stable]
        return float(np.percentile(ok, q)) if ok.size else math.nan

    @property
    def ms_max(self) -> float | None:
        """Worst Ms over the variants with a stable linear loop (None without margins)."""
        ok = self.ms[np.isfinite(self.ms)]
        if not self.eigen_stable.size:
            return None
        return float(ok.max()) if ok.size else math.inf

    def as_json(self) -> dict[str, Any]:
        """The `modes.<mode>` entry of the JSON report (nan/inf as null)."""

        def num(x: float | None) -> float | None:
            return x if x is not None and math.isfinite(x) else None

        return {
            'stable_fraction': self.stable_fraction,
            'eigen_stable_fraction': self.eigen_stable_fraction,
            'rms_p50': num(self.percentile(50)),
            'rms_p95': num(self.percentile(95)),
            'rms_p99': num(self.percentile(99)),
            'rms_max': num(float(np.max(self.rms[self.stable])) if self.stable.any() else None),
            'ms_max': num(self.ms_max),
            'unstable_variants': [int(i) for i in np.nonzero(~self.stable)[0]],
        }


@dataclass(frozen=True, kw_only=True)
class MonteCarloResult:
    """Every mode of a run, and what it was run with."""

    scenario: Scenario
    uncertainty: Uncertainty
    settings: Settings
    modes: tuple[ModeSummary, ...]
    backend: str = 'in-process'
    lane_steps: int = 0

    def mode(self, name: str) -> ModeSummary:
        """The summary of one mode."""
        for m in self.modes:
            if m.mode == name:
                return m
        msg = f'no mode {name!r} in this result'
        raise KeyError(msg)

    def as_json(self) -> dict[str, Any]:
        """`modes.<mode>` (see `ModeSummary.as_json`) and the run's settings."""
        s = self.settings
        return {
            'modes': {m.mode: m.as_json() for m in self.modes},
            'scenario': self.scenario.name,
            'uncertainty': self.uncertainty.as_dict(),
            'variants': s.variants,
            'seeds': list(s.seeds),
            'duration_s': self.scenario.duration_s,
            'settle_s': self.scenario.settle_s,
            'dt': self.scenario.dt,
            'chunk': s.chunk,
            'sample_seed': s.sample_seed,
            'margins': s.margins,
            'cluster': self.backend,
            'lane_steps': self.lane_steps,
            'units': {'rms': 'urad', 'ms': '1'},
        }


def tasks_of(scenario: Scenario, uncertainty: Uncertainty, settings: Settings) -> list[ChunkTask]:
    """The chunks of a run: per mode, lanes in consecutive blocks of `settings.chunk`."""
    total = settings.lanes
    return [
        ChunkTask(
            scenario=scenario,
            uncertainty=uncertainty,
            mode=mode,
            seeds=settings.seeds,
            sample_seed=settings.sample_seed,
            start=start,
            stop=min(start + settings.chunk, total),
            margins=settings.margins,
        )
        for mode in settings.modes
        for start in range(0, total, settings.chunk)
    ]


def base_scenario(duration_s: float, name: str = BASE_SCENARIO) -> Scenario:
    """The scenario every variant starts from, run for `duration_s`."""
    return with_duration(load_scenario(name), duration_s)


def summarize(mode: str, settings: Settings, chunks: Sequence[ChunkResult]) -> ModeSummary:
    """Stitch the chunks of one mode back into per-variant arrays."""
    lanes, n_seeds = settings.lanes, len(settings.seeds)
    rms = np.full((lanes, 2), math.nan)
    bounded = np.zeros(lanes, dtype=bool)
    eig = np.zeros(settings.variants, dtype=bool)
    ms = np.full(settings.variants, math.nan)
    for c in chunks:
        rms[c.start : c.stop] = c.rms
        bounded[c.start : c.stop] = c.bounded
        for v, st, m in zip(c.variants, c.eigen_stable, c.ms, strict=True):
            eig[v], ms[v] = st, m
    stable = np.asarray(bounded.reshape(settings.variants, n_seeds).all(axis=1), dtype=np.bool_)
    per_variant = rms.reshape(settings.variants, n_seeds * 2).mean(axis=1) * URAD
    return ModeSummary(
        mode=mode,
        rms=np.where(stable, per_variant, math.nan),
        stable=stable,
        eigen_stable=eig if settings.margins else np.zeros(0, dtype=bool),
        ms=ms if settings.margins else np.zeros(0),
    )


def run_montecarlo(
    settings: Settings,
    *,
    uncertainty: Uncertainty | None = None,
    scenario: Scenario | None = None,
    backend: Backend | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> MonteCarloResult:
    """Run every mode on every variant x seed; `progress(lanes_done, lanes_total)`."""
    sc = scenario if scenario is not None else base_scenario(settings.duration_s)
    unc = uncertainty if uncertainty is not None else load_uncertainty(DEFAULT_UNCERTAINTY)
    run_on = backend if backend is not None else InProcess()
    tasks = tasks_of(sc, unc, settings)
    total = settings.lanes * len(settings.modes)
    done = 0

    def finished(_i: int, result: Any) -> None:
        nonlocal done
        done += result.stop - result.start
        if progress is not None:
            progress(done, total)

    if progress is not None:
        progress(0, total)
    results = run_on.map(run_chunk, tasks, finished)
    modes = tuple(
        summarize(m, settings, [r for r in results if r.mode == m]) for m in settings.modes
    )
    return MonteCarloResult(
        scenario=sc,
        uncertainty=unc,
        settings=settings,
        modes=modes,
        backend=run_on.name,
        lane_steps=total * sc.n_steps,
    )


def text_report(result: MonteCarloResult) -> str:
    """A table per mode (stability, RMS percentiles, worst Ms)."""
    s, sc = result.settings, result.scenario
    lines = [
        f'Monte Carlo on {sc.name}: {s.variants} variants x {len(s.seeds)} seeds, '
        f'{sc.duration_s:g} s at {1 / sc.dt:g} Hz ({sc.settle_s:g} s settling), '
        f'uncertainty {result.uncertainty.name}, {result.backend}',
    ]
    for m in result.modes:
        j = m.as_json()

        def fmt(x: float | None, spec: str = '.3f') -> str:
            return '-' if x is None else format(x, spec)

        eig = m.eigen_stable_fraction
        lines += [
            '',
            f'{m.mode.upper()}',
            f'  stable (time domain)      {100 * m.stable_fraction:6.2f} %   '
            f'({int((~m.stable).sum())} of {m.stable.size} unstable)',
            f'  stable (loop eigenvalues) {"-" if eig is None else f"{100 * eig:6.2f} %"}',
            f'  RMS p50 / p95 / p99 / max {fmt(j["rms_p50"])} / {fmt(j["rms_p95"])} / '
            f'{fmt(j["rms_p99"])} / {fmt(j["rms_max"])} urad',
            f'  worst-case Ms             {fmt(j["ms_max"])}',
        ]
    return '\n'.join(lines)
