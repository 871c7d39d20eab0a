"""Live error statistics of the analysis node (no ROS): windows, reference hold, ASD layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsm_analysis.errors import AnalysisError
from fsm_analysis.live import (
    ASD_LABELS,
    STATS_LABELS,
    LiveErrorAnalysis,
    LiveSettings,
    asd_peak,
    format_stats,
)
from fsm_msgs_py.cdr import encode_vector3_stamped
from fsm_msgs_py.convert import matrix_to_multiarray, multiarray_to_matrix

DT_NS = 200_000  # 5 kHz


def _feed(live: LiveErrorAnalysis, x: np.ndarray, start: int = 0, batch: int = 997) -> np.ndarray:
    stamps = (np.arange(x.shape[0]) + start) * DT_NS
    for i in range(0, x.shape[0], batch):
        live.add_measured_cdr(encode_vector3_stamped(stamps[i : i + batch], x[i : i + batch]))
    return stamps


def test_rolling_stats_are_the_paper_metrics_of_the_last_window() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, [2e-6, 5e-6], size=(12000, 2))
    live = LiveErrorAnalysis(LiveSettings(window_s=1.0, asd_window_s=2.0))
    _feed(live, x)
    stats = live.stats()
    assert stats is not None
    assert stats.shape == (2, 3)
    e = -x[-5000:]  # window of 1 s at 5 kHz; the error is reference (0) - measured
    want = np.stack([np.abs(e).max(0), np.abs(e).mean(0), np.sqrt((e * e).mean(0))], axis=1)
    np.testing.assert_allclose(stats, want, rtol=1e-12)
    assert live.samples == 12000
    assert live.rate_hz() == pytest.approx(5000.0)
    assert live.window_samples == 5000


def test_reference_is_held_and_subtracted() -> None:
    live = LiveErrorAnalysis(LiveSettings(window_s=0.01))
    live.add_reference_cdr(encode_vector3_stamped([0, 10 * DT_NS], [[1e-3, 0.0], [2e-3, -1e-3]]))
    x = np.zeros((20, 2))
    _feed(live, x)
    e = live._select(1.0)
    np.testing.assert_allclose(e[:10], [[1e-3, 0.0]] * 10)
    np.testing.assert_allclose(e[10:], [[2e-3, -1e-3]] * 10)


def test_repeated_stamps_count_once_and_a_restart_starts_a_new_window() -> None:
    live = LiveErrorAnalysis(LiveSettings(window_s=1.0, asd_window_s=1.0))
    stamps = np.array([0, 1, 1, 2, 2, 3]) * DT_NS
    live.add_measured_cdr(encode_vector3_stamped(stamps, np.ones((6, 2)) * 1e-6))
    assert live.samples == 4
    assert live.skipped == 2
    live.add_measured_cdr(encode_vector3_stamped([2 * DT_NS], [[5.0, 5.0]]))  # old: skipped
    assert live.samples == 4
    # a plant restarted much later counts from 0 again
    late = np.arange(10_000, 10_010) * DT_NS
    live.add_measured_cdr(encode_vector3_stamped(late, np.ones((10, 2)) * 1e-6))
    live.add_measured_cdr(encode_vector3_stamped([0, DT_NS], [[3e-6, 3e-6], [3e-6, 3e-6]]))
    assert live.restarts == 1
    stats = live.stats()
    assert stats is not None
    assert stats[0, 0] == pytest.approx(3e-6)


def test_malformed_messages_are_counted_not_fatal() -> None:
    live = LiveErrorAnalysis()
    good = encode_vector3_stamped([0, DT_NS], [[1e-6, 2e-6], [1e-6, 2e-6]])
    live.add_measured_cdr([good[0], b'\x00\x01\x00\x00junk', good[1]])
    assert live.malformed == 1
    assert live.samples == 2
    live.add_measured_cdr(encode_vector3_stamped([2 * DT_NS], [[math.nan, 0.0]]))
    assert live.malformed == 2


def test_asd_layout_and_parseval() -> None:
    rng = np.random.default_rng(2)
    n = 10000
    t = np.arange(n) / 5000.0
    x = np.column_stack([3e-6 * np.sin(2 * np.pi * 100 * t), 1e-6 * rng.standard_normal(n)])
    live = LiveErrorAnalysis(LiveSettings(asd_window_s=2.0, asd_nperseg=1024))
    _feed(live, x)
    asd = live.asd()
    assert asd is not None
    assert asd.shape == (3, 513)
    assert asd[0, 0] == 0.0
    assert asd[0, -1] == pytest.approx(2500.0)
    df = asd[0, 1] - asd[0, 0]
    # integral of the PSD = variance (white noise axis) within Welch's estimation error
    assert float(np.sum(asd[2] ** 2) * df) == pytest.approx(float(np.var(x[:, 1])), rel=0.1)
    f, _ = asd_peak(asd)
    assert f == pytest.approx(100.0, abs=5.0)
    # both matrices fit the contract's Float64MultiArray layout
    for matrix, labels in ((asd, ASD_LABELS), (live.stats(), STATS_LABELS)):
        msg = matrix_to_multiarray(matrix, labels=labels)
        np.testing.assert_array_equal(multiarray_to_matrix(msg), matrix)
    assert 'tip max' in format_stats(live.stats())


def test_empty_and_invalid_settings() -> None:
    live = LiveErrorAnalysis()
    assert live.stats() is None
    assert live.asd() is None
    assert math.isnan(live.rate_hz())
    with pytest.raises(AnalysisError):
        LiveSettings(window_s=0.0)
    with pytest.raises(AnalysisError):
        LiveSettings(asd_nperseg=4)
