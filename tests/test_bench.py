"""The benchmark scripts keep running (they are not run by the test command otherwise).

They measure, they do not assert speed (docs/benchmarks.md has the figures): these tests
only hold them working, so a restructure cannot leave one broken until someone benchmarks.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).parents[1] / 'bench'


@pytest.mark.parametrize('script', sorted(BENCH.glob('*.py')), ids=lambda p: p.name)
def test_every_benchmark_imports_and_parses_its_options(script: Path) -> None:
    run = subprocess.run(
        [sys.executable, str(script), '--help'],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert 'usage:' in run.stdout


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('raw', [False, True])
def test_the_graph_benchmarks_ping_pong_really_bounces(raw: bool) -> None:
    spec = importlib.util.spec_from_file_location('bench_graph', BENCH / 'graph.py')
    assert spec is not None
    assert spec.loader is not None
    graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(graph)
    rate = graph.ping_pong(300, raw=raw)  # two processes, 300 round trips
    assert math.isfinite(rate)
    assert 10 < rate < 1e6  # round trips per second: a real run, neither stuck nor empty
