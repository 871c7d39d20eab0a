"""The simulated mirror: saturation, exact linear dynamics, sensor noise, quantization.

`MirrorPlant` advances every lane and axis at once (arrays of shape (lanes, axes)). Each lane
has its own seeded noise stream, drawn in blocks; numpy's generators give the same sequence
whatever the block size, so a plant stepped sample by sample (the ROS node) and one stepped
by the offline engine produce bitwise the same noise for the same seed.

Lanes may also be different mirrors (`lane_configs`, e.g. the plants of a Monte Carlo
study): each lane then has its own period model and noise level. Their state counts may
differ; every model is padded with zero states to the largest count, which is exact (a
padded state starts at zero, never moves and is never observed).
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
        lane_configs: Sequence[PlantConfig] | None = None,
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
        self.lane_configs: tuple[PlantConfig, ...] | None = None
        self._n_states = self.model.n_states
        self._sigma: float | FloatArray
        if lane_configs is None:
            self._At = np.ascontiguousarray(self.model.A.T)
            self._bu = self.model.B[:, 0].copy()
            self._bd = self.model.B[:, 1].copy()
            self._Bsub_t = np.ascontiguousarray(self.model.B_substep.T)
            self._Ct = self.model.C.T
            self._sigma = config.sensor.noise_rms
        else:
            self._lanes_from(tuple(lane_configs))
        self._noisy = bool(np.any(np.asarray(self._sigma) > 0))
        self._lim = config.command_limit
        sensor = config.sensor
        self._q = sensor.quantization
        if sensor.noise_color_hz is not None:
            self._ar = math.exp(-2.0 * math.pi * sensor.noise_color_hz * self.dt)
        else:
            self._ar = 0.0
        self._ar_gain = math.sqrt(1.0 - self._ar * self._ar)
        self.reset()

    def _lanes_from(self, configs: tuple[PlantConfig, ...]) -> None:
        """Per-lane period models, padded to the largest state count (see the module doc)."""
        lanes = self.shape[0]
        if len(configs) != lanes:
            msg = f'lane_configs needs one config per lane ({lanes}), got {len(configs)}'
            raise PlantError(msg)
        base = self.config
        for j, c in enumerate(configs):
            shared = (
                ('substeps', c.substeps, base.substeps),
                ('command_limit', c.command_limit, base.command_limit),
                ('sensor.quantization', c.sensor.quantization, base.sensor.quantization),
                ('sensor.noise_color_hz', c.sensor.noise_color_hz, base.sensor.noise_color_hz),
            )
            for name, got, want in shared:
                if got != want:
                    msg = f'lane_configs[{j}].{name} is {got}, but every lane must share {want}'
                    raise PlantError(msg)
        models = [linear_plant(c, self.dt) for c in configs]
        n = max(m.n_states for m in models)
        S = base.substeps
        At = np.zeros((lanes, n, n))
        bu = np.zeros((lanes, 1, n))
        bd = np.zeros((lanes, 1, n))
        Bsub_t = np.zeros((lanes, S, n))
        Ct = np.zeros((lanes, n, 3))
        for j, m in enumerate(models):
            k = m.n_states
            At[j, :k, :k] = m.A.T
            bu[j, 0, :k] = m.B[:, 0]
            bd[j, 0, :k] = m.B[:, 1]
            Bsub_t[j, :, :k] = m.B_substep.T
            Ct[j, :k, :] = m.C.T
        # (lanes, axes, n) @ (lanes, n, n) is one batched product: every lane its own matrix.
        self._At, self._bu, self._bd, self._Bsub_t, self._Ct = At, bu, bd, Bsub_t, Ct
        self._sigma = np.array([[c.sensor.noise_rms] for c in configs])
        self._n_states = n
        self.lane_configs = configs

    def reset(self) -> None:
        """Mirror at rest, sample 0, noise streams restarted."""
        self.k = 0
        self._x = np.zeros((*self.shape, self._n_states))
        self._gens = [noise_generator(s) for s in self.seeds]
        self._noise_buf = np.zeros((0, *self.shape))
        self._noise_pos = 0
        self._ar_state = np.zeros(self.shape)
        self.saturated_samples = 0
        self.applied = np.zeros(self.shape)
        self._observe()

    # -- noise ------------------------------------------------------------------------------

    def set_noise_rms(self, noise_rms: float) -> None:
        """Change the white sensor noise of every lane (a live parameter of the plant node)."""
        if not (math.isfinite(noise_rms) and noise_rms >= 0):
            msg = f'sensor.noise_rms must be >= 0 rad, got {noise_rms}'
            raise PlantError(msg)
        self._sigma = (
            float(noise_rms)
            if self.lane_configs is None
            else np.full((self.shape[0], 1), noise_rms)
        )
        self._noisy = noise_rms > 0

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
        z = self._x @ self._Ct  # (lanes, axes, 3)
        clean = z[..., 0]
        y = clean + self._next_noise() if self._noisy else clean.copy()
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
