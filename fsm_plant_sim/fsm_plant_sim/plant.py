"""The simulated mirror: saturation, exact linear dynamics, sensor noise, quantization.

`MirrorPlant` advances every lane and axis at once (arrays of shape (lanes, axes)). Each lane
has its own seeded noise stream, drawn in blocks; numpy's generators give the same sequence
whatever the block size, so a plant stepped sample by sample (the ROS node) and one stepped
by the offline engine produce bitwise the same noise for the same seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_plant_sim.config import PlantConfig
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.model import LinearPlant, linear_plant

FloatArray = NDArray[np.float64]

#: Stream id that separates the sensor-noise stream of a seed from its other uses.
NOISE_STREAM = 0x6E6F6973
_NOISE_BLOCK = 4096


def noise_generator(seed: int) -> np.random.Generator:
    """The sensor-noise generator of one lane."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), NOISE_STREAM]))


class MirrorPlant:
    """Lanes x axes of the mirror. Construct with keyword arguments only."""

    def __init__(
        self,
        *,
        config: PlantConfig,
        dt: float,
        n_axes: int = 2,
        seeds: Sequence[int] = (0,),
    ) -> None:
        if n_axes < 1:
            msg = f'n_axes must be >= 1, got {n_axes}'
            raise PlantError(msg)
        if len(seeds) < 1:
            msg = 'need at least one seed (one lane)'
            raise PlantError(msg)
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
                msg = f'seeds must be integers >= 0, got {s!r}'
                raise PlantError(msg)
        self.config = config
        self.dt = float(dt)
        self.model: LinearPlant = linear_plant(config, self.dt)
        self.seeds = tuple(int(s) for s in seeds)
        self.shape = (len(self.seeds), int(n_axes))
        self._At = np.ascontiguousarray(self.model.A.T)
        self._bu = self.model.B[:, 0].copy()
        self._bd = self.model.B[:, 1].copy()
        self._Bsub_t = np.ascontiguousarray(self.model.B_substep.T)
        self._C = self.model.C
        self._lim = config.command_limit
        sensor = config.sensor
        self._sigma = sensor.noise_rms
        self._q = sensor.quantization
        if sensor.noise_color_hz is not None:
            self._ar = math.exp(-2.0 * math.pi * sensor.noise_color_hz * self.dt)
        else:
            self._ar = 0.0
        self._ar_gain = math.sqrt(1.0 - self._ar * self._ar)
        self.reset()

    def reset(self) -> None:
        """Mirror at rest, sample 0, noise streams restarted."""
        self.k = 0
        self._x = np.zeros((*self.shape, self.model.n_states))
        self._gens = [noise_generator(s) for s in self.seeds]
        self._noise_buf = np.zeros((0, *self.shape))
        self._noise_pos = 0
        self._ar_state = np.zeros(self.shape)
        self.saturated_samples = 0
        self.applied = np.zeros(self.shape)
        self._observe()

    # -- noise ------------------------------------------------------------------------------

    def _next_noise(self) -> FloatArray:
        if self._noise_pos >= len(self._noise_buf):
            n_axes = self.shape[1]
            blocks = [g.standard_normal((_NOISE_BLOCK, n_axes)) for g in self._gens]
            self._noise_buf = np.stack(blocks, axis=1)
            self._noise_pos = 0
        w = self._noise_buf[self._noise_pos]
        self._noise_pos += 1
        if self._ar:
            self._ar_state = self._ar * self._ar_state + self._ar_gain * w
            return self._sigma * self._ar_state
        out: FloatArray = self._sigma * w
        return out

    def _observe(self) -> None:
        z = self._x @ self._C.T  # (lanes, axes, 3)
        clean = z[..., 0]
        y = clean + self._next_noise() if self._sigma > 0 else clean.copy()
        if self._q > 0:
            y = self._q * np.round(y / self._q)
        self.measured: FloatArray = y
        self.measured_clean: FloatArray = clean
        self.theta: FloatArray = z[..., 1]
        self.velocity: FloatArray = z[..., 2]

    # -- the step ---------------------------------------------------------------------------

    def step(self, command: ArrayLike, disturbance: ArrayLike | None = None) -> FloatArray:
        """Apply command u_k [V] and disturbance d_k [V, input-equivalent] for one period.

        `disturbance` has the plant's shape (held over the period) or a leading axis of
        `substeps` values (one per sub-step). Returns the measurement of sample k+1 [rad].
        Non-finite commands are rejected: the actuator driver holds the last good value.
        """
        u = np.asarray(command, dtype=float)
        if u.shape != self.shape:
            u = np.broadcast_to(u, self.shape)
        if not np.isfinite(u).all():
            u = np.where(np.isfinite(u), u, self.applied)
        lim = self._lim
        sat = np.abs(u) > lim
        if sat.any():
            self.saturated_samples += int(sat.sum())
            u = np.clip(u, -lim, lim)
        self.applied = u
        x = self._x @ self._At
        x += u[..., None] * self._bu
        if disturbance is not None:
            d = np.asarray(disturbance, dtype=float)
            if d.shape == self.shape:
                x += d[..., None] * self._bd
            elif d.shape == (self.config.substeps, *self.shape):
                x += np.moveaxis(d, 0, -1) @ self._Bsub_t
            else:
                msg = (
                    f'disturbance must have shape {self.shape} or '
                    f'{(self.config.substeps, *self.shape)}, got {d.shape}'
                )
                raise PlantError(msg)
        self._x = x
        self.k += 1
        self._observe()
        return self.measured

    @property
    def time_s(self) -> float:
        """Simulated time of the current sample."""
        return self.k * self.dt
