"""Benchmark of the Monte Carlo robustness study (issue 14).

The issue's figure: 10 000 plant variants x 3 modes (pid, dob, arc) x 2 s at 5 kHz, one seed
(3 x 10^8 lane-steps), in-process and on local Dask clusters of 1 and 2 workers, side by side:
wall time and lane-steps/s of the whole job (variant draws, vibration synthesis, the
vectorized engine, metrics; cluster start-up excluded, it is timed apart). The time-domain
part is what the figure measures; the linearized loops (eigenvalues, Ms) cost a fixed time
per variant and mode, measured apart on `--margin-variants` variants and reported per variant.
Every backend must give the same JSON numbers (checked).

    python bench/montecarlo.py [--variants N] [--duration S] [--chunk LANES] [--workers 1,2]
                               [--profile] [--json PATH]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import time
from pathlib import Path
from typing import Any

from fsm_analysis import compiled
from fsm_analysis import montecarlo as mc
from fsm_analysis.cluster import open_backend, parse_cluster


def run(settings: mc.Settings, cluster: str | None) -> tuple[float, float, dict[str, Any]]:
    """(start-up s, job wall s, JSON modes) of one backend."""
    t0 = time.perf_counter()
    with open_backend(parse_cluster(cluster) if cluster else None) as backend:
        t1 = time.perf_counter()
        res = mc.run_montecarlo(settings, backend=backend)
        wall = time.perf_counter() - t1
    return t1 - t0, wall, res.as_json()['modes']


def profile(settings: mc.Settings) -> str:
    """The top of cProfile's cumulative and own-time tables for one small in-process run."""
    pr = cProfile.Profile()
    pr.enable()
    mc.run_montecarlo(settings)
    pr.disable()
    out = io.StringIO()
    st = pstats.Stats(pr, stream=out)
    st.sort_stats('tottime').print_stats(12)
    return out.getvalue()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--variants', type=int, default=10_000)
    p.add_argument('--duration', type=float, default=2.0)
    p.add_argument('--chunk', type=int, default=mc.DEFAULT_CHUNK)
    p.add_argument('--workers', default='1,2', help='local cluster sizes to run')
    p.add_argument('--margin-variants', type=int, default=20)
    p.add_argument('--profile', action='store_true', help='cProfile a 200-variant pid run')
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args()
    settings = mc.Settings(
        variants=args.variants, duration_s=args.duration, chunk=args.chunk, margins=False
    )
    n_steps = mc.base_scenario(args.duration).n_steps
    lane_steps = settings.lanes * len(settings.modes) * n_steps
    print(
        f'{args.variants} variants x {len(settings.modes)} modes x {args.duration:g} s at 5 kHz = '
        f'{lane_steps:.3g} lane-steps, chunks of {args.chunk} lanes, '
        f'{os.cpu_count()} cores, {platform.processor() or platform.machine()}'
    )
    engine = (
        'compiled (numba)'
        if compiled.available() and os.environ.get('FSM_ENGINE') != 'numpy'
        else 'numpy'
    )
    print(f'engine path: {engine}')
    rows: list[dict[str, Any]] = []
    ref: dict[str, Any] | None = None
    for cluster in [None, *[f'local:{w}' for w in args.workers.split(',') if w]]:
        start, wall, modes = run(settings, cluster)
        same = ref is None or modes == ref
        ref = ref or modes
        rows.append(
            {
                'backend': cluster or 'in-process',
                'startup_s': start,
                'wall_s': wall,
                'lane_steps_per_s': lane_steps / wall,
                'identical': same,
            }
        )
        r = rows[-1]
        print(
            f'  {r["backend"]:11s} wall {wall:7.1f} s  {r["lane_steps_per_s"] / 1e6:6.2f} M lane-steps/s'
            f'  (start-up {start:4.1f} s)  results identical: {same}',
            flush=True,
        )
    small = mc.Settings(variants=args.margin_variants, duration_s=0.1, chunk=args.chunk)
    t0 = time.perf_counter()
    mc.run_montecarlo(small)
    with_margins = time.perf_counter() - t0
    t0 = time.perf_counter()
    mc.run_montecarlo(mc.Settings(variants=args.margin_variants, duration_s=0.1, margins=False))
    per_loop = (with_margins - (time.perf_counter() - t0)) / (args.margin_variants * 3)
    print(
        f'  linearized loop + margins: {1e3 * per_loop:.0f} ms per variant and mode '
        f'({per_loop * args.variants * 3:.0f} CPU-s for {args.variants} variants x 3 modes)'
    )
    doc: dict[str, Any] = {
        'variants': args.variants,
        'duration_s': args.duration,
        'chunk': args.chunk,
        'lane_steps': lane_steps,
        'backends': rows,
        'margins_s_per_variant_mode': per_loop,
        'cores': os.cpu_count(),
        'engine': engine,
    }
    if args.profile:
        text = profile(
            mc.Settings(variants=200, duration_s=args.duration, modes=('pid',), margins=False)
        )
        print(text)
        doc['profile'] = text
    if args.json:
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    return 0 if all(r['identical'] for r in rows) else 1


if __name__ == '__main__':
    raise SystemExit(main())
