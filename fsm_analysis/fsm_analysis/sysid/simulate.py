"""A white-noise sweep on the plant simulator, for `fsm-sysid --simulate` and the tests."""

from __future__ import annotations

from dataclasses import dataclass

from fsm_analysis.engine import Trace, simulate
from fsm_analysis.errors import SysIdError
from fsm_analysis.sysid.data import IdentifiedModel, SweepRecord
from fsm_control import (
    ConfigError,
    ControllerConfig,
)
from fsm_control.laws.excitation import ExciteConfig
from fsm_plant_sim import PlantConfig
from fsm_plant_sim.model import true_transfer


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulatedSweep:
    """A sweep run through the offline engine, and the truth it ran on."""

    record: SweepRecord
    trace: Trace
    controller: ControllerConfig
    plant: PlantConfig
    excite: ExciteConfig
    truth: IdentifiedModel


def truth_model(plant: PlantConfig) -> IdentifiedModel:
    """The simulator's true plant (errors and resonances applied) in model units."""
    num, den = true_transfer(plant)
    unit = plant.model.unit_rad
    return IdentifiedModel(
        num=tuple(float(v) / unit for v in num),
        den=tuple(float(v) for v in den),
        delay_s=plant.model.delay_s,
        unit_rad=unit,
    )


def simulate_sweep(
    *,
    controller: ControllerConfig | None = None,
    plant: PlantConfig | None = None,
    excite: ExciteConfig | None = None,
    duration_s: float = 10.0,
    seed: int = 0,
) -> SimulatedSweep:
    """Run mode `excite` on the plant simulator through the offline engine.

    Defaults: the paper-static scenario's controller and plant (equation 1, 5 kHz, two samples
    of latency, sensor noise 1.62 urad RMS) and the default `excite.*` section.
    """
    if controller is None or plant is None:
        from fsm_analysis.scenario import load_scenario

        sc = load_scenario('paper-static')
        controller = controller or sc.controller
        plant = plant or sc.plant
    ex = excite or controller.section('excite')
    if not isinstance(ex, ExciteConfig):
        msg = 'the controller has no excite section (is the excite law registered?)'
        raise SysIdError(msg)
    try:
        ctl = ControllerConfig(
            mode='excite', loop=controller.loop, sections={**controller.sections, 'excite': ex}
        )
    except ConfigError as exc:
        msg = f'invalid excitation: {exc}'
        raise SysIdError(msg) from exc
    dt = ctl.loop.dt
    n = round(duration_s / dt)
    if n < 1:
        msg = f'duration must be at least one sample, got {duration_s} s'
        raise SysIdError(msg)
    trace = simulate(controller=ctl, plant=plant, n_steps=n, seeds=(int(seed),))
    record = record_from_trace(trace, excite=ex, latency=plant.total_latency_samples)
    return SimulatedSweep(
        record=record,
        trace=trace,
        controller=ctl,
        plant=plant,
        excite=ex,
        truth=truth_model(plant),
    )


def record_from_trace(
    trace: Trace, *, excite: ExciteConfig, latency: int | None = None, lane: int = 0
) -> SweepRecord:
    """The `SweepRecord` of one lane of an engine trace run in mode excite."""
    return SweepRecord(
        dt=trace.dt,
        command=trace.command[:, lane, :],
        measured=trace.measured[:, lane, :],
        excitation=trace.estimate[:, lane, :],
        closed_loop=excite.closed_loop,
        band=excite.band(trace.dt),
        latency_samples=latency,
        source=f'offline engine, seed {trace.seeds[lane]}',
    )
