"""Streaming guarantee: any request sizes give bitwise the series of one generate(N)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_vibration import (
    MountConfig,
    RandomVibration,
    Recording,
    ReplayConfig,
    ReplaySource,
    Tone,
    VibrationConfig,
    VibrationSource,
    get_profile,
    open_source,
    write_recording,
)

DT = 1.0 / 5000.0
TONES = (
    Tone(frequency_hz=97.0, amplitude_g=0.5, phase_rad=0.3),
    Tone(frequency_hz=410.0, amplitude_g=0.2, axes=(0,)),
)
CONFIG = VibrationConfig(profile='paper-table', tones=TONES, seed=42)
# Small blocks at 1 kHz (FIR of 1023 taps, 1026-sample blocks) keep many boundaries in play.
SMALL = VibrationConfig(profile=get_profile('airborne').truncated(500.0), tones=TONES, seed=1)

requests = st.lists(st.integers(min_value=0, max_value=3000), min_size=1, max_size=25)


def streamed(
    source: VibrationSource | ReplaySource, sizes: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    blocks = [source.next(n) for n in sizes]
    for n, block in zip(sizes, blocks, strict=True):
        assert block.table.shape == block.mirror.shape == (n, source.n_axes)
    return (
        np.concatenate([b.table for b in blocks]),
        np.concatenate([b.mirror for b in blocks]),
    )


@settings(max_examples=40, deadline=None)
@given(sizes=requests)
def test_source_requests_are_bitwise_one_generate(sizes: list[int]) -> None:
    source = VibrationSource(config=SMALL, dt=1e-3)
    whole = source.generate(sum(sizes))
    table, mirror = streamed(source, sizes)
    assert source.samples_emitted == sum(sizes)
    assert np.array_equal(table, whole.table)
    assert np.array_equal(mirror, whole.mirror)


@settings(max_examples=10, deadline=None)
@given(sizes=st.lists(st.integers(min_value=0, max_value=12_000), min_size=1, max_size=8))
def test_source_at_5khz_is_bitwise_one_generate(sizes: list[int]) -> None:
    source = VibrationSource(config=CONFIG, dt=DT)
    whole = source.generate(sum(sizes))
    table, mirror = streamed(source, sizes)
    assert np.array_equal(table, whole.table)
    assert np.array_equal(mirror, whole.mirror)


def test_single_samples_like_the_node() -> None:
    source = VibrationSource(config=SMALL, dt=1e-3)
    whole = source.generate(2500)
    table, mirror = streamed(source, [1] * 2500)
    assert np.array_equal(table, whole.table)
    assert np.array_equal(mirror, whole.mirror)


@settings(max_examples=30, deadline=None)
@given(sizes=requests)
def test_synth_requests_are_bitwise_one_generate(sizes: list[int]) -> None:
    synth = RandomVibration(get_profile('paper-table'), dt=DT, n_axes=3, seed=9, tones=TONES)
    whole = synth.generate(sum(sizes))
    parts = np.concatenate([synth.next(n) for n in sizes])
    assert np.array_equal(parts, whole)


def test_same_seed_same_series_different_seed_different() -> None:
    a = VibrationSource(config=CONFIG, dt=DT).generate(20_000)
    b = VibrationSource(config=CONFIG, dt=DT).generate(20_000)
    c = VibrationSource(config=VibrationConfig(tones=TONES, seed=43), dt=DT).generate(20_000)
    assert np.array_equal(a.table, b.table)
    assert np.array_equal(a.mirror, b.mirror)
    assert not np.allclose(a.table, c.table)
    # Axes are independent streams, not copies.
    assert abs(np.corrcoef(a.table[:, 0], a.table[:, 1])[0, 1]) < 0.05


def test_reset_and_generate_do_not_disturb_each_other() -> None:
    source = VibrationSource(config=CONFIG, dt=DT)
    first = source.next(7000)
    source.generate(3000)  # must not move the stream
    second = source.next(5000)
    source.reset()
    assert source.samples_emitted == 0
    again = source.next(12_000)
    assert np.array_equal(again.table, np.concatenate([first.table, second.table]))


def test_table_does_not_depend_on_mount_or_axis_count() -> None:
    with_mount = VibrationSource(config=CONFIG, dt=DT).generate(20_000)
    no_mount = VibrationSource(
        config=VibrationConfig(tones=TONES, seed=42, mount=None), dt=DT
    ).generate(20_000)
    other_mount = VibrationSource(
        config=VibrationConfig(tones=TONES, seed=42, mount=MountConfig(f_n_hz=5.0, zeta=0.02)),
        dt=DT,
    ).generate(20_000)
    assert np.array_equal(with_mount.table, no_mount.table)
    assert np.array_equal(with_mount.table, other_mount.table)
    assert np.array_equal(no_mount.mirror, no_mount.table)
    one_axis = VibrationSource(config=CONFIG, dt=DT, n_axes=1).generate(20_000)
    assert np.array_equal(one_axis.table[:, 0], with_mount.table[:, 0])


def test_seed_none_draws_entropy_that_reproduces_the_run() -> None:
    source = VibrationSource(config=VibrationConfig(seed=None), dt=DT)
    again = VibrationSource(config=VibrationConfig(seed=source.seed), dt=DT)
    assert np.array_equal(source.generate(9000).table, again.generate(9000).table)


@pytest.fixture(scope='module')
def recording_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 900))  # uneven 1 kHz-ish recording
    path = tmp_path_factory.mktemp('rec') / 'table.csv'
    write_recording(path, Recording(t=t, accel=rng.standard_normal((900, 3))))
    return path


@settings(max_examples=30, deadline=None)
@given(sizes=requests, loop=st.booleans())
def test_replay_requests_are_bitwise_one_generate(
    recording_csv: Path, sizes: list[int], loop: bool
) -> None:
    source = ReplaySource(config=ReplayConfig(path=str(recording_csv), loop=loop), dt=DT)
    total = sum(sizes) if loop else min(sum(sizes), source.remaining or 0)
    whole = source.generate(total)
    kept, used = [], 0
    for n in sizes:
        if used + n > total:
            break
        kept.append(n)
        used += n
    table, mirror = streamed(source, kept)
    assert np.array_equal(table, whole.table[:used])
    assert np.array_equal(mirror, whole.mirror[:used])


def test_open_source_dispatches(recording_csv: Path) -> None:
    assert isinstance(open_source(CONFIG, dt=DT), VibrationSource)
    assert isinstance(open_source(ReplayConfig(path=str(recording_csv)), dt=DT), ReplaySource)
