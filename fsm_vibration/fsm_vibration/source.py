"""Vibration sources: table and mirror-base acceleration per axis, streamed or all at once.

`VibrationSource` synthesizes the table vibration from a PSD profile (plus tones) and passes
it through the mount; `ReplaySource` does the same with a recorded table acceleration. Both
hand out `VibrationBlock`s of shape (n, n_axes) in m/s^2, and for both any sequence of
`next(n)` is bitwise the series `generate(N)` returns, because all arithmetic (noise, FFT,
tones, interpolation, mount filter) runs on fixed internal blocks.
"""

from __future__ import annotations

import abc
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from fsm_vibration._blocks import BlockQueue, FloatArray, check_count, check_dt, check_n_axes
from fsm_vibration.errors import ReplayExhaustedError, VibrationError
from fsm_vibration.mount import MountConfig, MountFilter
from fsm_vibration.profiles import PsdProfile, get_profile
from fsm_vibration.replay import ReplayStream, load_recording
from fsm_vibration.synth import RandomVibration, Tone


@dataclass(frozen=True, kw_only=True)
class VibrationBlock:
    """Table and mirror-base linear acceleration, each shape (n, n_axes) [m/s^2], and the
    mirror base's angular acceleration about the same axes (n, n_axes) [rad/s^2] (zeros
    unless the source has a rotation)."""

    table: FloatArray
    mirror: FloatArray
    angular: FloatArray

    def __len__(self) -> int:
        return int(self.table.shape[0])


@dataclass(frozen=True, kw_only=True)
class VibrationConfig:
    """Synthetic vibration: a PSD profile (name, file or object), tones, mount and seed.

    `rms_g` rescales the profile to that table RMS [g]. `mount=None` feeds the table motion
    to the mirror unchanged. `seed=None` draws OS entropy (the source reports it as `seed`).
    """

    profile: str | os.PathLike[str] | PsdProfile = 'paper-table'
    rms_g: float | None = None
    tones: tuple[Tone, ...] = ()
    mount: MountConfig | None = field(default_factory=MountConfig)
    seed: int | None = 0
    resolution_hz: float = 1.0
    #: Angular acceleration of the mirror base [rad/s^2 per m/s^2]: a series of the same
    #: spectrum as the linear one, through the same mount, but independent of it (its own
    #: noise streams of the seed), scaled by this factor; 0 = no rotation. A rocking base, a
    #: second excitation point: the part of the disturbance a linear accelerometer misses.
    rotation_scale: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rotation_scale) and self.rotation_scale >= 0.0):
            msg = f'rotation_scale must be finite and >= 0, got {self.rotation_scale!r}'
            raise VibrationError(msg)
        if isinstance(self.profile, os.PathLike):
            object.__setattr__(self, 'profile', os.fspath(self.profile))
        if not isinstance(self.profile, str | PsdProfile) or self.profile == '':
            msg = (
                f'profile must be a profile name, a file path or a PsdProfile, got {self.profile!r}'
            )
            raise VibrationError(msg)
        if self.rms_g is not None and not (math.isfinite(self.rms_g) and self.rms_g > 0.0):
            msg = f'rms_g must be None or finite and > 0 g, got {self.rms_g!r}'
            raise VibrationError(msg)
        object.__setattr__(self, 'tones', tuple(self.tones))
        for tone in self.tones:
            if not isinstance(tone, Tone):
                msg = f'tones must be Tone instances, got {type(tone).__name__}'
                raise VibrationError(msg)
        if self.mount is not None and not isinstance(self.mount, MountConfig):
            msg = f'mount must be a MountConfig or None, got {type(self.mount).__name__}'
            raise VibrationError(msg)
        seed = self.seed
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            msg = f'seed must be an integer >= 0 or None, got {seed!r}'
            raise VibrationError(msg)
        if not (math.isfinite(self.resolution_hz) and self.resolution_hz > 0.0):
            msg = f'resolution_hz must be finite and > 0 Hz, got {self.resolution_hz!r}'
            raise VibrationError(msg)

    def resolved_profile(self) -> PsdProfile:
        """The table PSD profile, looked up or loaded, rescaled to `rms_g` if given."""
        if isinstance(self.profile, PsdProfile):
            profile = self.profile
        else:
            profile = get_profile(self.profile)
        return profile if self.rms_g is None else profile.scaled_to(self.rms_g)


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """Replayed vibration: a recorded table acceleration CSV, optional looping, mount."""

    path: str | os.PathLike[str]
    loop: bool = False
    mount: MountConfig | None = field(default_factory=MountConfig)

    def __post_init__(self) -> None:
        if isinstance(self.path, os.PathLike):
            object.__setattr__(self, 'path', os.fspath(self.path))
        if not isinstance(self.path, str) or not self.path:
            msg = f'replay path must be a non-empty file path, got {self.path!r}'
            raise VibrationError(msg)
        if self.mount is not None and not isinstance(self.mount, MountConfig):
            msg = f'mount must be a MountConfig or None, got {type(self.mount).__name__}'
            raise VibrationError(msg)


class AccelSource(Protocol):
    """What the vibration node and the offline engine use of a source."""

    dt: float
    n_axes: int

    @property
    def samples_emitted(self) -> int: ...
    def next(self, n: int) -> VibrationBlock: ...
    def generate(self, n: int) -> VibrationBlock: ...
    def reset(self) -> None: ...


class _BlockSource(abc.ABC):
    """Shared streaming of (table | mirror) internal blocks into `VibrationBlock`s."""

    dt: float
    n_axes: int
    #: Columns of an internal block: table | mirror (2 n_axes), | angular (3 n_axes).
    _width: int

    def __init__(self, *, total_samples: int | None, rotation: bool = False) -> None:
        self._total_samples = total_samples
        self._samples_emitted = 0
        self._width = (3 if rotation else 2) * self.n_axes
        self._queue = BlockQueue(self._stream().__next__, self._width)

    @abc.abstractmethod
    def _stream(self) -> Iterator[FloatArray]:
        """The internal blocks of the source, each (block, width): table | mirror [| angular]."""

    @property
    def samples_emitted(self) -> int:
        """Samples returned by `next` since construction or the last `reset`."""
        return self._samples_emitted

    def _split(self, rows: FloatArray) -> VibrationBlock:
        # Contiguous copies: consumers (message conversion, recorders) expect plain arrays.
        n = self.n_axes
        angular = rows[:, 2 * n :] if self._width > 2 * n else np.zeros((len(rows), n))
        return VibrationBlock(
            table=np.ascontiguousarray(rows[:, :n]),
            mirror=np.ascontiguousarray(rows[:, n : 2 * n]),
            angular=np.ascontiguousarray(angular),
        )

    def _check(self, n: int, emitted: int) -> int:
        n = check_count(n)
        if self._total_samples is not None and emitted + n > self._total_samples:
            msg = (
                f'{self._what()} has {self._total_samples - emitted} samples left, {n} '
                f'requested (enable looping to replay it continuously)'
            )
            raise ReplayExhaustedError(msg)
        return n

    def _what(self) -> str:
        return type(self).__name__

    def next(self, n: int) -> VibrationBlock:
        """The next `n` samples of table and mirror-base acceleration."""
        n = self._check(n, self._samples_emitted)
        block = self._split(self._queue.take(n))
        self._samples_emitted += n
        return block

    def generate(self, n: int) -> VibrationBlock:
        """The first `n` samples of the series (the streaming position is not touched)."""
        n = self._check(n, 0)
        return self._split(BlockQueue(self._stream().__next__, self._width).take(n))

    def reset(self) -> None:
        """Restart at sample 0 (the same series again)."""
        self._queue = BlockQueue(self._stream().__next__, self._width)
        self._samples_emitted = 0


class VibrationSource(_BlockSource):
    """Synthetic table vibration and the mirror-base vibration behind the mount."""

    def __init__(self, *, config: VibrationConfig, dt: float, n_axes: int = 2) -> None:
        self.config = config
        self.dt = check_dt(dt)
        self.n_axes = check_n_axes(n_axes)
        self.profile = config.resolved_profile()
        warmup = 0
        if config.mount is not None:
            # Fail early (Nyquist) and size the pre-roll that makes the mount stationary.
            warmup = MountFilter(config.mount, dt=self.dt, n_axes=self.n_axes).warmup_samples
        rotation = config.rotation_scale > 0.0
        # With a rotation the synthesis runs 2 n_axes axes: the first n_axes are the linear
        # series (bitwise those of a source without rotation: per-axis child streams of the
        # seed), the others the independent angular ones.
        self.synth = RandomVibration(
            self.profile,
            dt=self.dt,
            n_axes=(2 if rotation else 1) * self.n_axes,
            seed=config.seed,
            # tones shake the base, not its rotation: 'all axes' means the linear ones
            tones=tuple(
                t
                if t.axes is not None or not rotation
                else replace(t, axes=tuple(range(self.n_axes)))
                for t in config.tones
            ),
            resolution_hz=config.resolution_hz,
            preroll_samples=warmup,
        )
        super().__init__(total_samples=None, rotation=rotation)

    @property
    def seed(self) -> int:
        """The seed in use (the drawn OS entropy when the config says None)."""
        return self.synth.seed

    def _stream(self) -> Iterator[FloatArray]:
        mount = self.config.mount
        n, width = self.n_axes, self.synth.n_axes
        filt = None if mount is None else MountFilter(mount, dt=self.dt, n_axes=width)
        scale = self.config.rotation_scale
        for i, table in enumerate(self.synth.blocks()):
            mirror = table if filt is None else filt.process(table)
            if i >= self.synth.preroll_blocks:
                if width == n:
                    yield np.hstack((table, mirror))
                else:
                    yield np.hstack((table[:, :n], mirror[:, :n], scale * mirror[:, n:]))


class ReplaySource(_BlockSource):
    """Recorded table acceleration, resampled to `dt`, and the mirror-base one behind the mount."""

    def __init__(self, *, config: ReplayConfig, dt: float, n_axes: int = 2) -> None:
        self.config = config
        self.dt = check_dt(dt)
        self.n_axes = check_n_axes(n_axes)
        self.replay = ReplayStream(
            load_recording(config.path), dt=self.dt, n_axes=self.n_axes, loop=config.loop
        )
        if config.mount is not None:
            MountFilter(config.mount, dt=self.dt, n_axes=self.n_axes)  # fail early (Nyquist)
        super().__init__(total_samples=self.replay.total_samples)

    @property
    def remaining(self) -> int | None:
        """Samples left before a non-looping replay ends (None when looping)."""
        total = self.replay.total_samples
        return None if total is None else total - self._samples_emitted

    def _what(self) -> str:
        return f'replay of {self.replay.recording.source}'

    def _stream(self) -> Iterator[FloatArray]:
        mount = self.config.mount
        filt = None if mount is None else MountFilter(mount, dt=self.dt, n_axes=self.n_axes)
        for i, table in enumerate(self.replay.blocks()):
            if filt is not None and i == 0:
                # No pre-history to warm up on: start the mount at rest under the first
                # sample (a recording with an offset, e.g. gravity, then has no step).
                filt.reset(initial=table[0])
            mirror = table if filt is None else filt.process(table)
            yield np.hstack((table, mirror))


def open_source(
    config: VibrationConfig | ReplayConfig, *, dt: float, n_axes: int = 2
) -> VibrationSource | ReplaySource:
    """The source a config describes (synthetic or replayed)."""
    if isinstance(config, VibrationConfig):
        return VibrationSource(config=config, dt=dt, n_axes=n_axes)
    if isinstance(config, ReplayConfig):
        return ReplaySource(config=config, dt=dt, n_axes=n_axes)
    msg = f'expected a VibrationConfig or ReplayConfig, got {type(config).__name__}'
    raise VibrationError(msg)
