"""Cost of a BLAS thread pool on the suite's small matrices (docs/benchmarks.md).

OPENBLAS_NUM_THREADS=1 python bench/blas_threads.py
python bench/blas_threads.py      # run directly, not through a console entry: the default pool
"""

from __future__ import annotations

import argparse
import os
import time

from fsm_analysis.prediction import predict
from fsm_analysis.scenario import load_scenario


def main() -> int:
    argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    ).parse_args()  # no options: the environment chooses the pool
    sc = load_scenario('paper-vibration')
    predict(sc, 'dob')  # warm up
    t0 = time.perf_counter()
    for mode in ('pid', 'dob', 'arc'):
        for _ in range(3):
            predict(sc, mode)
    ms = (time.perf_counter() - t0) / 9 * 1e3
    threads = os.environ.get('OPENBLAS_NUM_THREADS', 'default pool')
    print(f'prediction.predict: {ms:.1f} ms per call (OPENBLAS_NUM_THREADS={threads})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
