"""Benchmark of the offline engine (issue 4).

1. Wall time of the full `fsm-experiment paper` set: 6 cases (static, vibration x pid, dob,
   arc), 3 seeds, 10 s each at 5 kHz, 2 axes -- simulation, vibration synthesis, metrics,
   spectra and predictions included (figures and diagnostics excluded).
2. Engine throughput in lane-steps per second (one lane = one seed, both axes) for one
   vectorized PID simulation at 1 to 10 000 lanes (the peak is `peak_lane_steps_per_s`;
   each law at 4 000 lanes too), beside python-control's `input_output_response` on the same
   discrete PID closed loop (the exact linearization of the same law and plant) in the same
   run, and the ratio. Both outputs are compared, so the two really computed the same thing.

    python bench/engine.py [--json PATH] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import control
import numpy as np

from fsm_analysis.engine import run_lanes, simulate, vibration_disturbance
from fsm_analysis.experiment import run_experiment
from fsm_analysis.montecarlo import LaneStats
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.scenario import load_scenario
from fsm_vibration import Coupling


def full_set(duration: float) -> tuple[float, dict[str, float]]:
    scs = [load_scenario('paper-static'), load_scenario('paper-vibration')]
    t0 = time.perf_counter()
    res = run_experiment(scs, seeds=(0, 1, 2), duration_s=duration)
    wall = time.perf_counter() - t0
    return wall, {f'{c.condition}/{c.mode}': c.metrics.rms for c in res.cases}


@functools.lru_cache(maxsize=4)
def _disturbance(lanes: int, n: int) -> np.ndarray:
    """The paper's vibration of `lanes` seeds (synthesized once per size: it is not timed)."""
    sc = load_scenario('paper-vibration')
    assert sc.vibration is not None
    return vibration_disturbance(
        sc.vibration, Coupling(gain=sc.plant.coupling), dt=sc.dt, n_steps=n, seeds=range(lanes)
    )


def throughput(
    lanes: int, seconds: float, mode: str = 'pid', *, compiled: bool = True, stats: bool = False
) -> tuple[float, np.ndarray, np.ndarray]:
    """Lane-steps/s of one run: `simulate` (a full trace), or with `stats` `run_lanes` into
    the Monte Carlo's per-lane statistics (what a design study keeps); compiled or numpy."""
    sc = load_scenario('paper-vibration')
    n = round(seconds / sc.dt)
    seeds = tuple(range(lanes))
    dist = _disturbance(lanes, n)
    quiet = replace(sc.plant, sensor=replace(sc.plant.sensor, noise_rms=0.0))
    kw = {
        'controller': replace(sc.controller, mode=mode),
        'plant': quiet,
        'n_steps': n,
        'seeds': seeds,
        'disturbance': dist,
        'compiled': compiled,
    }
    out = np.zeros(0)

    def run() -> None:
        nonlocal out
        if stats:
            sink = LaneStats(n_steps=n, n_settle=0, lanes=lanes, axes=2, limit=quiet.command_limit)
            run_lanes(**kw, sink=sink)  # type: ignore[arg-type]
        else:
            out = simulate(**kw).error[:, 0, 0]  # type: ignore[arg-type]

    # The best of two runs: the first of a size also pays the kernel's first touch of its
    # trace arrays (8 floats per lane, axis and sample), which is not the engine's speed.
    walls = []
    for _ in range(2):
        t0 = time.perf_counter()
        run()
        walls.append(time.perf_counter() - t0)
    return lanes * n / min(walls), out, dist


def python_control(seconds: float) -> tuple[float, np.ndarray, np.ndarray]:
    sc = load_scenario('paper-vibration')
    n = round(seconds / sc.dt)
    an = loop_analysis(sc, 'pid')
    cl = an.closed  # inputs (r, d, n), outputs (e_meas, e_true, u)
    sys = control.ss(cl.A, cl.B, cl.C, cl.D, sc.dt)
    dist = vibration_disturbance(
        sc.vibration, Coupling(gain=sc.plant.coupling), dt=sc.dt, n_steps=n, seeds=(0,)
    )
    u = np.zeros((3, n))
    u[1] = dist[:, 0, 0]
    t = np.arange(n) * sc.dt
    t0 = time.perf_counter()
    resp = control.input_output_response(sys, t, u)
    wall = time.perf_counter() - t0
    return n / wall, np.asarray(resp.outputs)[0], dist


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--json', type=Path, default=None)
    p.add_argument('--quick', action='store_true', help='1 s runs instead of 10 s (smoke test)')
    args = p.parse_args()
    duration = 1.0 if args.quick else 10.0
    # The first run in a process also loads the compiled kernel (numba's cache).
    first, _ = full_set(duration)
    wall, rms = full_set(duration)
    print(
        f'full paper set: 6 cases x 3 seeds x {duration:g} s at 5 kHz x 2 axes: {wall:.2f} s wall '
        f'(goal < 2 s; {first:.2f} s as the first run of a process)'
    )
    pc_rate, pc_err, _ = python_control(2.0)
    one_rate, our_err, _ = throughput(1, 2.0)
    match = float(np.max(np.abs(our_err[: len(pc_err)] - pc_err)))
    table = {}
    print(
        f'python-control input_output_response, same PID loop (LTI, 1 lane x 1 axis): {pc_rate:,.0f} steps/s'
    )
    print('lane-steps/s (one lane = both axes of one seed), PID:')
    print(
        f'{"lanes":>6s} {"compiled, trace":>16s} {"compiled, stats":>16s} {"numpy, trace":>14s}'
        f' {"compiled x python-control":>26s}'
    )
    numpy_table: dict[int, float] = {}
    stats_table: dict[int, float] = {}
    for lanes in (1, 12, 100, 1000, 4000, 10000):
        seconds = 2.0 if lanes < 100 else (0.4 if lanes <= 1000 else 0.1)
        rate = one_rate if lanes == 1 else throughput(lanes, seconds)[0]
        table[lanes] = rate
        stats_table[lanes] = throughput(lanes, seconds, stats=True)[0]
        numpy_table[lanes] = throughput(lanes, seconds, compiled=False)[0]
        print(
            f'{lanes:6d} {rate:16,.0f} {stats_table[lanes]:16,.0f} {numpy_table[lanes]:14,.0f}'
            f' {rate / pc_rate:26.1f}'
        )
    peak_lanes = max(stats_table, key=lambda k: stats_table[k])
    peak = stats_table[peak_lanes]
    print(
        f'peak: {peak:,.0f} lane-steps/s at {peak_lanes} lanes (compiled, per-lane statistics; '
        f'goal >= 10 M: {"met" if peak >= 1e7 else "not met"}); the numpy path peaks at '
        f'{max(numpy_table.values()):,.0f}'
    )
    per_mode = {m: throughput(4000, 0.1, m, stats=True)[0] for m in ('pid', 'dob', 'arc')}
    print(
        'each law at 4000 lanes (compiled, statistics): '
        + ', '.join(f'{m} {r:,.0f}' for m, r in per_mode.items())
    )
    print(
        f'one lane: {one_rate:,.0f} lane-steps/s = {one_rate / pc_rate:.1f}x python-control '
        f'(goal: no slower, >= 1x)'
    )
    rate = table[1000]
    print(f'ratio at 1000 lanes: {rate / pc_rate:.1f}x (target >= 50x)')
    print(
        f'max |error difference| engine vs python-control over 2 s: {match:.3g} rad (same loop, noise off)'
    )
    if args.json:
        doc = {
            'full_set_wall_s': wall,
            'full_set_first_run_wall_s': first,
            'full_set_duration_s': duration,
            'rms_urad': rms,
            'engine_lane_steps_per_s': {str(k): v for k, v in table.items()},
            'peak_lane_steps_per_s': peak,
            'peak_lanes': peak_lanes,
            'compiled_stats_lane_steps_per_s': {str(k): v for k, v in stats_table.items()},
            'numpy_lane_steps_per_s': {str(k): v for k, v in numpy_table.items()},
            'lane_steps_per_s_4000_lanes_by_mode': per_mode,
            'python_control_steps_per_s': pc_rate,
            'ratio_1000_lanes': rate / pc_rate,
            'ratio_single_lane': one_rate / pc_rate,
            'max_abs_diff_rad': match,
            'machine': {
                'cpus': os.cpu_count(),
                'python': platform.python_version(),
                'numpy': np.__version__,
                'control': control.__version__,
            },
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    return 0 if math.isfinite(rate) else 1


if __name__ == '__main__':
    raise SystemExit(main())
