"""Streaming random vibration synthesized from a PSD profile, plus sine-on-random tones.

Method: unit-variance white Gaussian noise, one independent `numpy.random.Generator` stream
per axis, through a linear-phase FIR shaping filter designed by frequency sampling of
`sqrt(psd(f) * fs / 2)`: white noise of variance 1 has the one-sided PSD 2/fs, so the output's
one-sided PSD is the profile. The design grid has M = 2**ceil(log2(fs / resolution_hz))
points (8192, i.e. 0.61 Hz bins, at 5 kHz for the default 1 Hz), the impulse response is
shifted to be causal and Hann-windowed (M - 1 taps), then scaled so that its energy is the
profile's exact mean square (the window smooths the band edges over about two bins and
would otherwise lose a few tenths of a percent).

Streaming: the filter runs overlap-save on fixed internal blocks of M + 2 samples
(FFT length 2 M); requests only slice those blocks, so any sequence of `next(n)` returns
bitwise the series of one `generate(N)`. The stream is stationary from sample 0: the filter
history is pre-filled with noise "before" sample 0, drawn from a second, backward stream per
axis, so the series from sample 0 on does not depend on how much pre-history is computed.

Tones are evaluated from the absolute sample index k, `A sin(2 pi frac(f dt k) + phi)`, so
they stream identically and keep their phase over long runs.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy import fft, signal

from fsm_vibration._blocks import BlockQueue, FloatArray, check_count, check_dt, check_n_axes
from fsm_vibration.errors import NyquistError, VibrationError
from fsm_vibration.profiles import G0, PsdProfile

#: Largest FIR design grid accepted (0.3 Hz at 1 MHz is not a use case of this suite).
MAX_DESIGN_POINTS: Final = 2**22


@dataclass(frozen=True, kw_only=True)
class Tone:
    """A sine added to the random table vibration (sine-on-random).

    `amplitude_g` is the peak value [g]; `axes` selects the axes it is added to (None: all).
    """

    frequency_hz: float
    amplitude_g: float
    phase_rad: float = 0.0
    axes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0.0):
            msg = f'tone frequency must be finite and > 0 Hz, got {self.frequency_hz!r}'
            raise VibrationError(msg)
        if not (math.isfinite(self.amplitude_g) and self.amplitude_g >= 0.0):
            msg = f'tone amplitude must be finite and >= 0 g (peak), got {self.amplitude_g!r}'
            raise VibrationError(msg)
        if not math.isfinite(self.phase_rad):
            msg = f'tone phase must be finite, got {self.phase_rad!r}'
            raise VibrationError(msg)
        if self.axes is not None:
            axes = tuple(self.axes)
            if not axes or any(
                isinstance(a, bool) or not isinstance(a, int) or a < 0 for a in axes
            ):
                msg = f'tone axes must be a non-empty tuple of axis indices >= 0, got {self.axes!r}'
                raise VibrationError(msg)
            object.__setattr__(self, 'axes', axes)


def check_band(profile: PsdProfile, dt: float) -> None:
    """Raise `NyquistError` unless the whole profile lies at or below the Nyquist frequency.

    A profile partly above Nyquist is an error too, not silently cut: cutting changes the
    RMS the user asked for. `profile.truncated(0.5 / dt)` cuts it explicitly.
    """
    nyquist = 0.5 / dt
    if profile.f_max_hz <= nyquist:
        return
    where = 'entirely' if profile.f_min_hz >= nyquist else 'partly'
    msg = (
        f'profile {profile.name!r} ({profile.f_min_hz:g}-{profile.f_max_hz:g} Hz) lies {where} '
        f'above the Nyquist frequency {nyquist:g} Hz of dt={dt:g} s; use a smaller dt or cut '
        f'the profile with profile.truncated({nyquist:g})'
    )
    raise NyquistError(msg)


def design_fir(profile: PsdProfile, *, dt: float, resolution_hz: float = 1.0) -> FloatArray:
    """Linear-phase shaping FIR [g per unit white noise], odd length, delay (len - 1) / 2."""
    dt = check_dt(dt)
    check_band(profile, dt)
    if not (math.isfinite(resolution_hz) and resolution_hz > 0.0):
        msg = f'resolution_hz must be finite and > 0 Hz, got {resolution_hz!r}'
        raise VibrationError(msg)
    fs = 1.0 / dt
    m = max(64, 2 ** math.ceil(math.log2(fs / resolution_hz)))
    if m > MAX_DESIGN_POINTS:
        msg = f'FIR design grid of {m} points (fs {fs:g} Hz / resolution {resolution_hz:g} Hz) is too large'
        raise VibrationError(msg)
    freq = np.arange(m // 2 + 1) * (fs / m)
    amplitude = np.sqrt(profile.psd(freq) * (fs / 2.0))
    zero_phase = np.asarray(fft.irfft(amplitude, n=m), dtype=np.float64)
    window = np.asarray(signal.get_window('hann', m), dtype=np.float64)  # periodic: w[0] = 0
    causal = np.roll(zero_phase, m // 2) * window
    taps = causal[1:]  # drop the zero first tap: odd length, symmetric about (m - 2) / 2
    taps = 0.5 * (taps + taps[::-1])  # exact symmetry (exact linear phase) despite FFT rounding
    taps *= math.sqrt(profile.mean_square_g2() / float(np.sum(taps**2)))
    return taps


class RandomVibration:
    """Streaming PSD-shaped random table acceleration [m/s^2] with optional tones."""

    def __init__(
        self,
        profile: PsdProfile,
        *,
        dt: float,
        n_axes: int = 2,
        seed: int | None = 0,
        tones: Sequence[Tone] = (),
        resolution_hz: float = 1.0,
        preroll_samples: int = 0,
    ) -> None:
        self.profile = profile
        self.dt = check_dt(dt)
        self.n_axes = check_n_axes(n_axes)
        self.tones = tuple(tones)
        nyquist = 0.5 / self.dt
        for tone in self.tones:
            if not isinstance(tone, Tone):
                msg = f'tones must be Tone instances, got {type(tone).__name__}'
                raise VibrationError(msg)
            if tone.frequency_hz >= nyquist:
                msg = f'tone at {tone.frequency_hz:g} Hz is not below the Nyquist frequency {nyquist:g} Hz'
                raise NyquistError(msg)
            if tone.axes is not None and max(tone.axes) >= self.n_axes:
                msg = f'tone axes {tone.axes} out of range for {self.n_axes} axes'
                raise VibrationError(msg)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            msg = f'seed must be an integer >= 0 or None, got {seed!r}'
            raise VibrationError(msg)
        # seed=None draws OS entropy; `seed` then holds it, so the run can be repeated.
        entropy = np.random.SeedSequence(seed).entropy
        assert isinstance(entropy, int)  # an int seed or OS entropy, never a sequence here
        self.seed: int = entropy
        preroll_samples = check_count(preroll_samples, 'preroll_samples')
        taps = design_fir(profile, dt=self.dt, resolution_hz=resolution_hz) * G0
        taps.setflags(write=False)
        self.taps: FloatArray = taps
        self._history = len(taps) - 1
        self._nfft = 2 ** math.ceil(math.log2(2 * len(taps)))
        #: Samples per internal block: all arithmetic happens on blocks of this size.
        self.block_size: int = self._nfft - self._history
        #: Whole blocks computed before sample 0 (covering at least `preroll_samples`), for a
        #: downstream filter to settle on; `next`/`generate` skip them.
        self.preroll_blocks: int = -(-preroll_samples // self.block_size)
        self._taps_fft = fft.rfft(taps, n=self._nfft)
        self._samples_emitted = 0
        self._queue = self._new_queue()

    @property
    def first_index(self) -> int:
        """Absolute sample index of the first block `blocks()` yields (negative with pre-roll)."""
        return -self.preroll_blocks * self.block_size

    @property
    def samples_emitted(self) -> int:
        """Samples returned by `next` since construction or the last `reset`."""
        return self._samples_emitted

    def blocks(self) -> Iterator[FloatArray]:
        """Fixed internal blocks, shape (block_size, n_axes) [m/s^2], from `first_index` on.

        Each call starts an independent stream from the beginning.
        """
        n_pre = self.preroll_blocks * self.block_size + self._history
        forward: list[np.random.Generator] = []
        pre = np.empty((n_pre, self.n_axes))
        for axis, child in enumerate(np.random.SeedSequence(self.seed).spawn(self.n_axes)):
            # Per axis: one stream for samples >= 0 and one drawn backwards from -1 for the
            # pre-history, so neither depends on the number of axes or the pre-roll length.
            fwd_seq, back_seq = child.spawn(2)
            forward.append(np.random.Generator(np.random.PCG64(fwd_seq)))
            back = np.random.Generator(np.random.PCG64(back_seq))
            pre[:, axis] = back.standard_normal(n_pre)[::-1]
        history = pre[: self._history].copy()
        index = self.first_index
        block_no = 0
        b = self.block_size
        while True:
            if block_no < self.preroll_blocks:
                start = self._history + block_no * b
                noise = pre[start : start + b]
            else:
                noise = np.empty((b, self.n_axes))
                for axis, gen in enumerate(forward):
                    noise[:, axis] = gen.standard_normal(b)
            out = np.empty((b, self.n_axes))
            for axis in range(self.n_axes):
                # One 1-D transform per axis keeps each axis bitwise independent of n_axes.
                buf = np.concatenate((history[:, axis], noise[:, axis]))
                spec = fft.rfft(buf) * self._taps_fft
                out[:, axis] = fft.irfft(spec, n=self._nfft)[self._history :]
                history[:, axis] = buf[b:]
            self._add_tones(out, index)
            yield out
            index += b
            block_no += 1

    def _add_tones(self, out: FloatArray, start: int) -> None:
        if not self.tones:
            return
        k = np.arange(start, start + out.shape[0], dtype=np.int64)
        for tone in self.tones:
            cycles = k * (tone.frequency_hz * self.dt)
            # Only the fractional cycle enters the sine, so its argument stays small; the phase
            # error is that of the product, ~1e-16 k f dt cycles (1e-8 cycle after 55 h at 5 kHz).
            wave = (tone.amplitude_g * G0) * np.sin(
                2.0 * np.pi * (cycles - np.floor(cycles)) + tone.phase_rad
            )
            axes = range(self.n_axes) if tone.axes is None else tone.axes
            for axis in axes:
                out[:, axis] += wave

    def _from_zero(self) -> Iterator[FloatArray]:
        it = self.blocks()
        for _ in range(self.preroll_blocks):
            next(it)
        yield from it

    def _new_queue(self) -> BlockQueue:
        # Lazy: nothing is computed before the first request.
        return BlockQueue(self._from_zero().__next__, self.n_axes)

    def next(self, n: int) -> FloatArray:
        """The next `n` samples, shape (n, n_axes) [m/s^2]."""
        out = self._queue.take(n)
        self._samples_emitted += out.shape[0]
        return out

    def generate(self, n: int) -> FloatArray:
        """The first `n` samples of the series (the streaming position is not touched)."""
        return self._new_queue().take(n)

    def reset(self) -> None:
        """Restart the stream at sample 0 (same seed: same series)."""
        self._queue = self._new_queue()
        self._samples_emitted = 0
