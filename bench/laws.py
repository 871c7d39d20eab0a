"""Cost of one control-law step per mode: 2 axes (the controller node) and many lanes (engine).

    .venv/bin/python bench/laws.py                  # table, about 10 s
    .venv/bin/python bench/laws.py --json out.json  # and the figures as JSON

Each figure is the best (minimum) over `--repeats` timed blocks of `--steps` calls of
`law.step(measured, reference)` with small random inputs (the linear, unguarded path), in
microseconds per call. The minimum is the figure least disturbed by other processes; the
median is reported beside it. `--guarded` adds a row per mode for the path that rejects an
element (NaN on the first axis of every lane) in every step of a running law.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fsm_control import LoopConfig, create, modes
from fsm_control.registry import law_class


def time_law(
    mode: str,
    shape: tuple[int, ...],
    *,
    steps: int,
    repeats: int,
    guarded: bool = False,
    compiled: bool = False,
) -> tuple[float, float]:
    """(best, median) microseconds per `step` of `mode` on arrays of `shape`, with the numpy
    step or the compiled one (`ControlLaw.use_compiled`, what the controller node runs)."""
    law = create(mode, loop=LoopConfig(), shape=shape)
    if compiled:
        law.use_compiled()
    rng = np.random.default_rng(0)
    ys = 1e-6 * rng.standard_normal((steps, *shape))
    r = np.zeros(shape)
    step = law.step
    for y in ys[: min(steps, 200)]:  # warm-up on valid samples (leaves start-up behind)
        step(y, r)
    if guarded:
        ys[:, ..., 0] = np.nan  # then the first axis is rejected in every sample (every lane)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for y in ys:
            step(y, r)
        per_call.append((time.perf_counter() - t0) / steps * 1e6)
    return min(per_call), statistics.median(per_call)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('--json', type=Path, metavar='PATH', help='write the figures as JSON')
    parser.add_argument('--steps', type=int, default=2000, help='calls per timed block (2000)')
    parser.add_argument('--repeats', type=int, default=5, help='timed blocks per figure (5)')
    parser.add_argument('--lanes', type=int, default=1000, help='lanes of the wide case (1000)')
    parser.add_argument(
        '--modes', nargs='+', default=None, help='modes to time (default: every registered mode)'
    )
    parser.add_argument('--guarded', action='store_true', help='also time the rejecting path')
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.lanes < 1:
        parser.error('--steps, --repeats and --lanes must be >= 1')
    selected = tuple(args.modes) if args.modes else modes()
    unknown = [m for m in selected if m not in modes()]
    if unknown:
        parser.error(f'unknown mode(s) {", ".join(unknown)}; available: {", ".join(modes())}')

    cases: list[tuple[str, tuple[int, ...], bool, bool]] = []
    for mode in selected:
        engines = (False, True) if law_class(mode).compiled else (False,)
        for compiled in engines:
            cases.append((mode, (2,), False, compiled))
            cases.append((mode, (args.lanes, 2), False, compiled))
            if args.guarded:
                cases.append((mode, (2,), True, compiled))
                cases.append((mode, (args.lanes, 2), True, compiled))

    rows: list[dict[str, Any]] = []
    print(
        f'{"mode":<6} {"shape":<12} {"step":<9} {"path":<8} {"best us/step":>13} '
        f'{"median":>9} {"ns/elem":>9}'
    )
    for mode, shape, guarded, compiled in cases:
        best, median = time_law(
            mode, shape, steps=args.steps, repeats=args.repeats, guarded=guarded, compiled=compiled
        )
        n = int(np.prod(shape))
        path = 'guarded' if guarded else 'linear'
        engine = 'compiled' if compiled else 'numpy'
        rows.append(
            {
                'mode': mode,
                'shape': list(shape),
                'step': engine,
                'path': path,
                'us_per_step': best,
                'us_per_step_median': median,
                'ns_per_element': best * 1e3 / n,
            }
        )
        print(
            f'{mode:<6} {shape!s:<12} {engine:<9} {path:<8} {best:13.2f} {median:9.2f} '
            f'{best * 1e3 / n:9.2f}'
        )
    if args.json is not None:
        meta = {
            'python': sys.version.split()[0],
            'numpy': np.__version__,
            'machine': platform.machine(),
            'steps': args.steps,
            'repeats': args.repeats,
        }
        args.json.write_text(json.dumps({'meta': meta, 'results': rows}, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
