"""Whole-run loop statistics against numpy on the same samples."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_runtime.timing import BIN_S, RANGE_S, IntervalStats


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 2 * RANGE_S, allow_nan=False), min_size=1, max_size=400))
def test_percentiles_bracket_numpys_within_a_bin(values: list[float]) -> None:
    stats = IntervalStats()
    for v in values:
        stats.add(v)
    arr = np.asarray(values)
    assert stats.count == arr.size
    s = stats.summary('x')
    assert math.isclose(s['x_max_us'], 1e6 * arr.max(), rel_tol=1e-12)
    assert math.isclose(s['x_mean_us'], 1e6 * arr.mean(), rel_tol=1e-9, abs_tol=1e-6)
    for q, key in ((0.5, 'x_p50_us'), (0.99, 'x_p99_us')):
        # numpy's 'inverted_cdf' is the sample value our bin holds; we report its upper edge
        exact = float(np.quantile(arr, q, method='inverted_cdf'))
        got = s[key] * 1e-6
        if exact < RANGE_S - BIN_S:
            assert exact - 1e-12 <= got <= exact + BIN_S + 1e-12, (q, exact, got)
        else:  # beyond the histogram: the maximum bounds it
            assert math.isclose(got, arr.max(), rel_tol=1e-12)


def test_ticks_measure_intervals_and_an_empty_run_has_no_figures() -> None:
    stats = IntervalStats()
    assert stats.summary('p') == {}
    for t in (0.0, 0.001, 0.002, 0.0035):
        stats.tick(t)
    assert stats.count == 3
    assert stats.last == 0.0035
    assert math.isclose(stats.summary('p')['p_max_us'], 1500.0)
    assert math.isnan(IntervalStats().percentile(0.5))
