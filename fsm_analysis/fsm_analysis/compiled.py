"""The engine's compiled path: a whole run of PID, DOB or ARC on the plant, in numba.

One lane and axis of the engine is one scalar recursion: the law of `fsm_control.base`
(`ControlLaw._step`, with the add-ons of `laws/dob.py` and `laws/arc.py`), compiled once in
`fsm_control.kernel.law_sample` (the step the controller node runs too), and the plant of
`fsm_plant_sim.plant` (`MirrorPlant.step`). numpy runs it as ~100 array operations per
sample, each over every lane (about 0.3 us of work per lane-step at best); compiled, each
element runs its samples in registers and the lanes run on every core (numba `prange`).

What is compiled is the difference equations only. Every coefficient comes from the law and
plant objects the numpy path uses (`ControlLaw.coefficients`, the plant's period model), so
the design rules, validation and discretization keep one home; the kernel writes each
equation in the operation order of the numpy code and `tests/fsm_analysis/test_compiled.py`
holds both paths equal within 1e-12 rad on every law and option it covers.

Covered (`supported` says why not otherwise): modes pid, dob, arc; every anti-windup, clamp
and derivative option; the velocity estimate (not a measured velocity); no feedforward, no
mode or parameter schedule; the disturbance given in volts (not a base motion); one shared or
per-lane plants, with noise (white or colored), quantization, latency and saturation. The
input guard (NaN, beyond `MEASUREMENT_LIMIT`) holds the element's output as the numpy law does.
The ROS controller node runs the same `law_sample` (`fsm_control.kernel.step_elements`, on
its law's own state arrays) unless its `law_engine` parameter is numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsm_control import ControllerConfig
from fsm_control.base import ANTIWINDUP_CODES, ControlLaw
from fsm_control.registry import law_class, modes
from fsm_plant_sim import MirrorPlant

FloatArray = NDArray[np.float64]

#: Samples per kernel call at most: the plant's noise is drawn between calls, and a sink gets
#: them. With many lanes a block is shorter (`BLOCK_ELEMENTS`).
BLOCK = 1024
#: Lanes x axes x samples of one block's arrays at most (32 MB each): they are allocated once
#: and reused (an array this size, allocated per block, is mapped fresh and page-faulted
#: every time), and a block long enough keeps the per-call cost of the threads small.
BLOCK_ELEMENTS = 1 << 22


def supported(
    controller: ControllerConfig,
    *,
    schedule: object,
    base: object,
    disturbance: FloatArray | None,
) -> str | None:
    """Why this run needs the numpy path (None: the kernel runs it)."""
    if not law_class(controller.mode).compiled:
        return f'mode {controller.mode!r} has no compiled law'
    if controller.feedforward.mode != 'none':
        return 'a feedforward is on'
    if schedule:
        return 'a schedule switches the mode or parameters'
    if base is not None:
        return 'the disturbance comes from a base motion'
    if controller.loop.velocity.source != 'difference':
        return 'the velocity is measured'
    if disturbance is not None and disturbance.ndim != 3:
        return 'the disturbance has sub-steps'
    return None


def available() -> bool:
    """numba is installed."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _kernel() -> Any:
    """The compiled kernel (`_kernel.py`: numba is imported only when a run needs it; the
    machine code is compiled on the first use on a machine, then loaded from numba's cache)."""
    from fsm_analysis import _kernel

    return _kernel.run_block


def run(
    *,
    law: ControlLaw,
    plant: MirrorPlant,
    n_steps: int,
    reference: FloatArray | None,
    disturbance: FloatArray | None,
    sink: Any,
    progress: Any = None,
) -> None:
    """Run a fresh `law` on a fresh `plant` for `n_steps`, giving `sink` every sample."""
    kernel = _kernel()
    from fsm_control.kernel import coefficient_arrays

    lanes, n_axes = plant.shape
    co = law.coefficients()
    p, arc, sos1, sos2, lat = coefficient_arrays(co, law.addon_coefficients(), law.mode)
    ls = np.zeros((11, n_axes, lanes))
    ls[10] = law.disturbance_estimate.T  # ARC starts dhat at its projection of 0
    fresh = np.ones((n_axes, lanes), dtype=np.bool_)
    f1 = np.zeros((max(len(sos1), 1), 2, n_axes, lanes))
    f2 = np.zeros((max(len(sos2), 1), 2, n_axes, lanes))
    vbuf = np.zeros((lat + 1, n_axes, lanes))
    mats = plant.lane_matrices()
    x = np.zeros((mats['A'].shape[0], n_axes, lanes))
    applied = np.zeros((n_axes, lanes))
    ymeas = np.ascontiguousarray(plant.measured.T)
    block = max(8, min(BLOCK, BLOCK_ELEMENTS // (lanes * n_axes)))
    no_ref = np.zeros((lanes, n_axes, block))
    no_dist = np.zeros((lanes, n_axes, 1))
    # reused by every block: a sink copies what it keeps (engine.Sink)
    outs = {name: np.empty((lanes, n_axes, block)) for name in ('meas', 'theta', 'cmd', 'est')}
    for k0 in range(0, n_steps, block):
        nb = min(block, n_steps - k0)
        noise = plant.noise_block(nb)
        if nb < block:  # the last block: contiguous arrays of its own (one kernel signature)
            outs = {name: np.empty((lanes, n_axes, nb)) for name in outs}
            no_ref = np.zeros((lanes, n_axes, nb))
        out = outs
        ref = no_ref if reference is None else _samples_last(reference[k0 : k0 + nb])
        dist = no_dist if disturbance is None else _samples_last(disturbance[k0 : k0 + nb])
        kernel(
            nb,
            law.mode_id,
            ANTIWINDUP_CODES[co['antiwindup']],
            bool(co['d_on_velocity']),
            p,
            arc,
            sos1,
            sos2,
            lat,
            ls,
            fresh,
            f1,
            f2,
            vbuf,
            mats['A'],
            mats['bu'],
            mats['bd'],
            mats['C'],
            mats['states'],
            x,
            applied,
            ymeas,
            float(plant.config.command_limit),
            float(plant.config.sensor.quantization),
            noise,
            noise.shape[2] > 0,
            ref,
            dist,
            disturbance is not None,
            out['meas'],
            out['theta'],
            out['cmd'],
            out['est'],
        )
        # to the sink as (samples, lanes, axes) views
        deliver(
            sink,
            k0,
            reference=ref.transpose(2, 0, 1),
            measured=out['meas'].transpose(2, 0, 1),
            theta=out['theta'].transpose(2, 0, 1),
            command=out['cmd'].transpose(2, 0, 1),
            estimate=out['est'].transpose(2, 0, 1),
            mode_id=law.mode_id,
            disturbance=None if disturbance is None else disturbance[k0 : k0 + nb],
        )
        if progress is not None:
            progress((k0 + nb) / n_steps)


def _samples_last(block: FloatArray) -> FloatArray:
    """(samples, lanes, axes) -> a contiguous (lanes, axes, samples) copy."""
    return np.ascontiguousarray(block.transpose(1, 2, 0))


def deliver(sink: Any, k0: int, **block: Any) -> None:
    """Hand a block of samples to `sink`: at once if it has a `block` method, else one
    `sample` call per sample (engine.Sink)."""
    if hasattr(sink, 'block'):
        sink.block(k0, **block)
        return
    dist = block['disturbance']
    for i in range(len(block['measured'])):
        sink.sample(
            k0 + i,
            reference=block['reference'][i],
            measured=block['measured'][i],
            theta=block['theta'][i],
            command=block['command'][i],
            estimate=block['estimate'][i],
            mode_id=block['mode_id'],
            accel=None,
            feedforward=np.zeros_like(block['command'][i]),
            disturbance=None if dist is None else dist[i],
        )


def warm() -> float:
    """Compile (or load) every compiled function once: the engine's kernel, the Monte Carlo
    statistics and the node's step (`fsm_control.kernel`), so that the first real run (and
    a controller node's start-up) loads machine code from numba's cache instead of
    compiling it (~20 s on a fresh install). Returns the seconds it took."""
    import time
    from dataclasses import replace

    from fsm_analysis.engine import run_lanes
    from fsm_analysis.montecarlo import LaneStats
    from fsm_control.switching import ModeSwitcher
    from fsm_plant_sim import PlantConfig

    t0 = time.perf_counter()
    plant = PlantConfig()
    for mode in (m for m in modes() if law_class(m).compiled):
        ctl = replace(ControllerConfig(), mode=mode)
        stats = LaneStats(n_steps=16, n_settle=0, lanes=2, axes=2, limit=plant.command_limit)
        run_lanes(controller=ctl, plant=plant, n_steps=16, seeds=[0, 1], sink=stats, compiled=True)
        switcher = ModeSwitcher(config=ctl, shape=(2,), compiled=True)
        switcher.step(np.zeros(2))
    return time.perf_counter() - t0


if __name__ == '__main__':
    print(f'fsm_analysis.compiled: numba code ready in {warm():.1f} s')
