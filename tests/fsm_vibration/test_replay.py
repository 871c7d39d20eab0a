"""Replay: CSV round trip, resampling, looping, the mount behind it, bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fsm_vibration import (
    MountConfig,
    MountFilter,
    Recording,
    ReplayConfig,
    ReplaySource,
    ReplayStream,
    load_recording,
    write_recording,
)
from fsm_vibration.errors import ReplayError, ReplayExhaustedError, VibrationError


def test_csv_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(500, dtype=np.float64) * np.float64(1e-3)
    rec = Recording(t=t, accel=rng.standard_normal((500, 3)))
    path = tmp_path / 'rec.csv'
    write_recording(path, rec)
    assert path.read_text().splitlines()[0] == 't,ax,ay,az'
    back = load_recording(path)
    assert np.array_equal(back.t, rec.t)
    assert np.array_equal(back.accel, rec.accel)
    # Replayed at its own rate without a mount: the samples themselves.
    source = ReplaySource(config=ReplayConfig(path=str(path), mount=None), dt=1e-3)
    assert source.remaining == 500
    block = source.next(500)
    assert np.array_equal(block.table, rec.accel[:, :2])
    assert np.array_equal(block.mirror, block.table)
    assert source.remaining == 0


def test_whitespace_comments_and_header(tmp_path: Path) -> None:
    path = tmp_path / 'rec.txt'
    path.write_text('# logged on rig 3\n time ax ay\n0.0 1 2\n0.5 3 4 # mid\n\n1.0 5 6\n')
    rec = load_recording(path)
    np.testing.assert_array_equal(rec.t, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(rec.accel, [[1, 2], [3, 4], [5, 6]])
    assert rec.n_channels == 2
    assert rec.duration_s == 1.0


def test_resampling_is_linear_interpolation(tmp_path: Path) -> None:
    # A piecewise-linear signal is reproduced exactly by linear interpolation at any rate.
    t = np.array([0.0, 0.1, 0.25, 0.4, 1.0]) + 3.0  # times need not start at 0 or be even
    accel = np.column_stack((t * 2.0 - 1.0, np.array([0.0, 1.0, -1.0, 0.5, 0.5])))
    path = tmp_path / 'rec.csv'
    write_recording(path, Recording(t=t, accel=accel))
    stream = ReplayStream(load_recording(path), dt=0.01)
    assert stream.total_samples == 101
    x = stream.generate(101)
    tk = np.arange(101) * 0.01
    np.testing.assert_allclose(x[:, 0], (tk + 3.0) * 2.0 - 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(x[:, 1], np.interp(tk, t - 3.0, accel[:, 1]), rtol=0, atol=1e-15)
    assert x[10, 1] == pytest.approx(1.0)
    assert x[25, 1] == pytest.approx(-1.0)


def test_looping_repeats_with_the_recording_period(tmp_path: Path) -> None:
    t = np.arange(200, dtype=np.float64) * np.float64(0.005)  # 1.0 s period at 200 Hz
    accel = np.column_stack((np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * 5 * t)))
    rec = Recording(t=t, accel=accel)
    stream = ReplayStream(rec, dt=0.001, loop=True)
    assert stream.remaining is None
    assert stream.period_s == pytest.approx(1.0)
    x = stream.generate(5000)
    np.testing.assert_allclose(x[1000:2000], x[:1000], atol=1e-9)
    np.testing.assert_allclose(x[::5][:200], accel, atol=1e-9)
    # The seam 0.995 s -> 1.0 s is interpolated between the last and the first sample.
    assert x[998, 0] == pytest.approx(accel[-1, 0] + 0.6 * (accel[0, 0] - accel[-1, 0]))


def test_non_looping_replay_ends_with_a_typed_error(tmp_path: Path) -> None:
    rec = Recording(t=np.arange(11, dtype=np.float64) * np.float64(0.1), accel=np.zeros((11, 2)))
    path = tmp_path / 'r.csv'
    write_recording(path, rec)
    source = ReplaySource(config=ReplayConfig(path=str(path), mount=None), dt=0.1)
    assert source.remaining == 11
    source.next(8)
    with pytest.raises(ReplayExhaustedError, match='3 samples left, 4 requested'):
        source.next(4)
    assert source.samples_emitted == 8  # nothing consumed by the failed request
    assert len(source.next(3)) == 3
    with pytest.raises(ReplayExhaustedError):
        source.generate(12)


def test_mount_behind_replay_starts_at_rest_on_the_first_sample(tmp_path: Path) -> None:
    n = 4000
    t = np.arange(n) / 5000.0
    rng = np.random.default_rng(4)
    accel = np.column_stack((rng.standard_normal(n), rng.standard_normal(n), np.full(n, 9.80665)))
    accel[:, 0] += 3.0  # an offset: no start transient may appear at the mirror
    path = tmp_path / 'r.csv'
    write_recording(path, Recording(t=t, accel=accel))
    source = ReplaySource(config=ReplayConfig(path=str(path)), dt=1 / 5000.0, n_axes=3)
    block = source.generate(n)
    filt = MountFilter(MountConfig(), dt=1 / 5000.0, n_axes=3)
    filt.reset(initial=accel[0])
    np.testing.assert_allclose(block.mirror, filt.process(accel), rtol=0, atol=1e-12)
    np.testing.assert_allclose(block.mirror[:, 2], 9.80665, rtol=1e-12)


@pytest.mark.parametrize(
    ('content', 'match'),
    [
        ('', 'holds no samples'),
        ('t,ax,ay\n', 'holds no samples'),
        ('# only comments\n', 'holds no samples'),
        ('0,1,2\n', 'at least 2 samples'),
        ('0,1,2\n0.1,1,2\n0.1,1,2\n', 'strictly increase, sample 2'),
        ('0,1,2\n0.2,1,2\n0.1,1,2\n', 'strictly increase'),
        ('0,1,2\n0.1,nan,2\n', 'NaN or Inf in sample 1'),
        ('0,1,2\n0.1,1,inf\n', 'NaN or Inf'),
        ('0,1\n0.1,1\n', 'expected 3 or 4 columns'),
        ('0,1,2\n0.1,1,2,3\n', '4 columns where earlier rows have 3'),
        ('0,1,2\n0.1,x,2\n', r':2: not a number'),
    ],
)
def test_bad_recordings_raise_replay_error(tmp_path: Path, content: str, match: str) -> None:
    path = tmp_path / 'bad.csv'
    path.write_text(content)
    with pytest.raises(ReplayError, match=match):
        load_recording(path)


def test_missing_recording_and_too_many_axes(tmp_path: Path) -> None:
    with pytest.raises(ReplayError, match='cannot read recording'):
        ReplaySource(config=ReplayConfig(path=str(tmp_path / 'none.csv')), dt=1e-3)
    rec = Recording(t=np.arange(3.0), accel=np.zeros((3, 2)))
    with pytest.raises(ReplayError, match='3 axes requested'):
        ReplayStream(rec, dt=0.1, n_axes=3)
    with pytest.raises(ReplayError, match='shape'):
        Recording(t=np.arange(3.0), accel=np.zeros((3, 1)))
    with pytest.raises(VibrationError, match='dt'):
        ReplayStream(rec, dt=-1.0)
    assert math.isclose(rec.duration_s, 2.0)
