"""The paper experiment: scenarios x modes x seeds through the offline engine.

Lanes that share controller and plant (the static and the vibration condition of one mode)
run in one vectorized simulation; modes run in parallel processes when `jobs` > 1.
Metrics are those of the paper (MAX, MEAN, RMS of the measured error after settling, urad),
averaged over seeds and axes (each seed x axis is one independent realization).
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from fsm_analysis import paper
from fsm_analysis.engine import Trace, simulate, vibration_disturbance
from fsm_analysis.errors import ScenarioError
from fsm_analysis.metrics import ErrorMetrics, Spectrum, error_metrics, mean_metrics, spectrum
from fsm_analysis.prediction import predict
from fsm_analysis.scenario import Scenario
from fsm_control import modes as registered_modes

FloatArray = NDArray[np.float64]
URAD = 1e6


@dataclass(frozen=True, kw_only=True)
class CaseResult:
    """One scenario (condition) under one mode."""

    scenario: str
    condition: str
    mode: str
    metrics: ErrorMetrics  # urad, mean over realizations
    realizations: tuple[ErrorMetrics, ...]  # urad, per seed x axis
    true_metrics: ErrorMetrics  # urad, error of the true angle
    spectrum: Spectrum  # rad^2/Hz, measured error, mean over realizations
    predicted_rms: float  # urad, frequency-domain prediction
    example: FloatArray  # measured error of the first realization after settling [rad]
    command_rms: float  # V
    saturated_fraction: float
    dt: float


@dataclass(frozen=True, kw_only=True)
class ExperimentResult:
    """All cases of a run."""

    cases: tuple[CaseResult, ...]
    seeds: tuple[int, ...]
    duration_s: float
    settle_s: float
    scenarios: tuple[Scenario, ...] = field(default=())

    def case(self, condition: str, mode: str) -> CaseResult:
        """The case of a condition and mode."""
        for c in self.cases:
            if c.condition == condition and c.mode == mode:
                return c
        msg = f'no case {condition}/{mode} in this result'
        raise KeyError(msg)

    @property
    def by_condition(self) -> bool:
        """True when every condition comes from one scenario (the paper's layout)."""
        return len({c.condition for c in self.cases}) == len({c.scenario for c in self.cases})

    def tables(self) -> dict[str, dict[str, dict[str, float]]]:
        """tables[condition][mode][max|mean|rms] in urad (keyed by scenario name instead when
        several scenarios share a condition)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for c in self.cases:
            key = c.condition if self.by_condition else c.scenario
            out.setdefault(key, {})[c.mode] = c.metrics.as_dict()
        return out


def _lane_series(trace: Trace, lane: int, n_settle: int) -> list[FloatArray]:
    err = trace.error[n_settle:, lane, :]
    return [np.ascontiguousarray(err[:, a]) for a in range(err.shape[1])]


def _run_group(args: tuple[str, tuple[Scenario, ...], tuple[int, ...]]) -> list[CaseResult]:
    mode, scenarios, seeds = args
    first = scenarios[0]
    n = first.n_steps
    lanes_seeds: list[int] = []
    dist_parts: list[FloatArray] = []
    for sc in scenarios:
        lanes_seeds.extend(seeds)
        if sc.condition == 'vibration' and sc.vibration is not None:
            from fsm_vibration import Coupling

            dist_parts.append(
                vibration_disturbance(
                    sc.vibration, Coupling(gain=sc.plant.coupling), dt=sc.dt, n_steps=n, seeds=seeds
                )
            )
        else:
            dist_parts.append(np.zeros((n, len(seeds), 2)))
    controller = replace(first.controller, mode=mode)
    trace = simulate(
        controller=controller,
        plant=first.plant,
        n_steps=n,
        seeds=lanes_seeds,
        disturbance=np.concatenate(dist_parts, axis=1),
    )
    results = []
    for j, sc in enumerate(scenarios):
        lanes = range(j * len(seeds), (j + 1) * len(seeds))
        records: list[FloatArray] = []
        true_records: list[FloatArray] = []
        for lane in lanes:
            records.extend(_lane_series(trace, lane, sc.n_settle))
            terr = trace.true_error[sc.n_settle :, lane, :]
            true_records.extend(np.ascontiguousarray(terr[:, a]) for a in range(terr.shape[1]))
        cmd = trace.command[sc.n_settle :, lanes.start : lanes.stop]
        lim = sc.plant.command_limit
        results.append(
            CaseResult(
                scenario=sc.name,
                condition=sc.condition,
                mode=mode,
                metrics=mean_metrics(records).scaled(URAD),
                realizations=tuple(error_metrics(r).scaled(URAD) for r in records),
                true_metrics=mean_metrics(true_records).scaled(URAD),
                spectrum=spectrum(records, sc.dt),
                predicted_rms=predict(replace(sc, controller=controller), mode).rms * URAD,
                example=records[0],
                command_rms=float(np.sqrt(np.mean(cmd**2))),
                saturated_fraction=float(np.mean(np.abs(cmd) >= lim * (1 - 1e-12))),
                dt=sc.dt,
            )
        )
    return results


def with_duration(scenario: Scenario, duration_s: float) -> Scenario:
    """The scenario run for `duration_s`; a short run keeps 80 % of its samples for metrics."""
    d = float(duration_s)
    return scenario.with_(duration_s=d, settle_s=min(scenario.settle_s, 0.2 * d))


def _compatible(a: Scenario, b: Scenario) -> bool:
    return (
        a.plant == b.plant
        and a.controller.loop == b.controller.loop
        and dict(a.controller.sections) == dict(b.controller.sections)
        and a.n_steps == b.n_steps
        and a.dt == b.dt
    )


def run_experiment(
    scenarios: Sequence[Scenario],
    *,
    modes: Sequence[str] = paper.MODES,
    seeds: Sequence[int] | None = None,
    duration_s: float | None = None,
    jobs: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> ExperimentResult:
    """Run every scenario under every mode; `seeds`/`duration_s` override the scenarios'."""
    if not scenarios:
        msg = 'no scenario to run'
        raise ScenarioError(msg)
    known = registered_modes()
    for m in modes:
        if m not in known:
            msg = f'unknown mode {m!r}; available: {", ".join(known)}'
            raise ScenarioError(msg)
    scs = [sc if duration_s is None else with_duration(sc, duration_s) for sc in scenarios]
    use_seeds = tuple(int(s) for s in (seeds if seeds is not None else scs[0].seeds))
    groups: list[list[Scenario]] = []
    for sc in scs:
        for g in groups:
            if _compatible(g[0], sc):
                g.append(sc)
                break
        else:
            groups.append([sc])
    tasks = [(m, tuple(g), use_seeds) for m in modes for g in groups]
    workers = jobs if jobs is not None else min(len(tasks), os.cpu_count() or 1)
    cases: list[CaseResult] = []
    done = 0
    if workers > 1 and len(tasks) > 1:
        ctx = multiprocessing.get_context('fork')
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for res in pool.map(_run_group, tasks):
                cases.extend(res)
                done += 1
                if progress:
                    progress(
                        f'{done}/{len(tasks)} runs done ({", ".join(f"{c.condition}/{c.mode}" for c in res)})'
                    )
    else:
        for task in tasks:
            res = _run_group(task)
            cases.extend(res)
            done += 1
            if progress:
                progress(
                    f'{done}/{len(tasks)} runs done ({", ".join(f"{c.condition}/{c.mode}" for c in res)})'
                )
    order = {m: i for i, m in enumerate(modes)}
    cases.sort(
        key=lambda c: (
            paper.CONDITIONS.index(c.condition) if c.condition in paper.CONDITIONS else 9,
            order[c.mode],
        )
    )
    return ExperimentResult(
        cases=tuple(cases),
        seeds=use_seeds,
        duration_s=scs[0].duration_s,
        settle_s=scs[0].settle_s,
        scenarios=tuple(scs),
    )


def ratio(a: float, b: float) -> float:
    """a / b, inf when b is 0."""
    return a / b if b else math.inf
