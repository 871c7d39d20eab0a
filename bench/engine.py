"""Benchmark of the offline engine (issue 4).

1. Wall time of the full `fsm-experiment paper` set: 6 cases (static, vibration x pid, dob,
   arc), 3 seeds, 10 s each at 5 kHz, 2 axes -- simulation, vibration synthesis, metrics,
   spectra and predictions included (figures and diagnostics excluded).
2. Engine throughput in lane-steps per second (one lane = one seed, both axes) for one
   vectorized PID simulation, beside python-control's `input_output_response` on the same
   discrete PID closed loop (the exact linearization of the same law and plant) in the same
   run, and the ratio. Both outputs are compared, so the two really computed the same thing.

    python bench/engine.py [--json PATH] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import control
import numpy as np

from fsm_analysis.engine import simulate, vibration_disturbance
from fsm_analysis.experiment import run_experiment
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.scenario import load_scenario
from fsm_vibration import Coupling


def full_set(duration: float) -> tuple[float, dict[str, float]]:
    scs = [load_scenario('paper-static'), load_scenario('paper-vibration')]
    t0 = time.perf_counter()
    res = run_experiment(scs, seeds=(0, 1, 2), duration_s=duration)
    wall = time.perf_counter() - t0
    return wall, {f'{c.condition}/{c.mode}': c.metrics.rms for c in res.cases}


def throughput(lanes: int, seconds: float) -> tuple[float, np.ndarray]:
    sc = load_scenario('paper-vibration')
    n = round(seconds / sc.dt)
    seeds = tuple(range(lanes))
    dist = vibration_disturbance(
        sc.vibration, Coupling(gain=sc.plant.coupling), dt=sc.dt, n_steps=n, seeds=seeds
    )
    quiet = replace(sc.plant, sensor=replace(sc.plant.sensor, noise_rms=0.0))
    t0 = time.perf_counter()
    trace = simulate(
        controller=replace(sc.controller, mode='pid'),
        plant=quiet,
        n_steps=n,
        seeds=seeds,
        disturbance=dist,
    )
    wall = time.perf_counter() - t0
    return lanes * n / wall, trace.error[:, 0, 0] if lanes else np.zeros(0), dist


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
    wall, rms = full_set(duration)
    print(
        f'full paper set: 6 cases x 3 seeds x {duration:g} s at 5 kHz x 2 axes: {wall:.2f} s wall (target < 10 s)'
    )
    pc_rate, pc_err, _ = python_control(2.0)
    one_rate, our_err, _ = throughput(1, 2.0)
    match = float(np.max(np.abs(our_err[: len(pc_err)] - pc_err)))
    table = {}
    print(
        f'python-control input_output_response, same PID loop (LTI, 1 lane x 1 axis): {pc_rate:,.0f} steps/s'
    )
    print(f'{"lanes":>6s} {"lane-steps/s":>14s} {"x python-control":>17s}')
    for lanes in (1, 12, 100, 1000):
        rate = one_rate if lanes == 1 else throughput(lanes, 0.4 if lanes >= 100 else 2.0)[0]
        table[lanes] = rate
        print(f'{lanes:6d} {rate:14,.0f} {rate / pc_rate:17.1f}')
    rate = table[1000]
    print(
        f'ratio at 1000 lanes: {rate / pc_rate:.1f}x (target >= 50x). One lane runs the full nonlinear law'
    )
    print('(guards, saturation, anti-windup) per step and is slower than an LTI-only simulation.')
    print(
        f'max |error difference| engine vs python-control over 2 s: {match:.3g} rad (same loop, noise off)'
    )
    if args.json:
        doc = {
            'full_set_wall_s': wall,
            'full_set_duration_s': duration,
            'rms_urad': rms,
            'engine_lane_steps_per_s': {str(k): v for k, v in table.items()},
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
