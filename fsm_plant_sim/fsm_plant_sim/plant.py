"""The simulated mirror: saturation, exact linear dynamics, sensor noise, quantization.

`MirrorPlant` advances every lane and axis at once (arrays of shape (lanes, axes)). Each lane
has its own seeded noise stream, drawn in blocks; numpy's generators give the same sequence
whatever the block size, so a plant stepped sample by sample (the ROS node) and one stepped
by the offline engine produce bitwise the same noise for the same seed.

Lanes may also be different mirrors (`lane_configs`, e.g. the plants of a Monte Carlo
study): each lane then has its own period model and noise level. Their state counts may
differ; every model is padded with zero states to the largest count, which is exact (a
padded state starts at zero, never moves and is never observed).

The state is kept state-major, lanes last, shape (states, axes, lanes): one plant is then one
matrix product over every lane and axis (a BLAS GEMM), and lanes with their own matrices are
one contraction over contiguous lanes. numpy's stacked products of many tiny matrices cost
about 100 ns per lane and were 70 % of the engine's time (bench/engine.py, docs/benchmarks.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_plant_sim.config import PlantConfig
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.model import LinearPlant, linear_plant

FloatArray = NDArray[np.float64]

#: Stream id that separates the sensor-noise stream of a seed from its other uses.
NOISE_STREAM = 0x6E6F6973
_NOISE_BLOCK = 4096


#: Lanes from which a plant draws its noise on several threads.
_NOISE_PARALLEL_LANES = 256
_NOISE_THREADS = max(1, min(4, os.cpu_count() or 1))
_POOL: list[ThreadPoolExecutor] = []


def _noise_workers(lanes: int) -> ThreadPoolExecutor | None:
    """The shared thread pool of the noise draws, for a plant of many lanes."""
    if lanes < _NOISE_PARALLEL_LANES or _NOISE_THREADS < 2:
        return None
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(_NOISE_THREADS, thread_name_prefix='plant-noise'))
    return _POOL[0]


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
            m = self.model
            self._A: FloatArray = np.ascontiguousarray(m.A)
            self._bu: FloatArray = m.B[:, 0].reshape(-1, 1, 1).copy()
            self._bd: FloatArray = m.B[:, 1].reshape(-1, 1, 1).copy()
            self._Bsub: FloatArray = np.ascontiguousarray(m.B_substep)
            self._C: FloatArray = np.ascontiguousarray(m.C)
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
        # Lanes last (see the module doc): A[i, j, lane], B[i, 1, lane], ...
        A = np.zeros((n, n, lanes))
        bu = np.zeros((n, 1, lanes))
        bd = np.zeros((n, 1, lanes))
        Bsub = np.zeros((n, S, lanes))
        C = np.zeros((3, n, lanes))
        for j, m in enumerate(models):
            k = m.n_states
            A[:k, :k, j] = m.A
            bu[:k, 0, j] = m.B[:, 0]
            bd[:k, 0, j] = m.B[:, 1]
            Bsub[:k, :, j] = m.B_substep
            C[:, :k, j] = m.C
        self._A, self._bu, self._bd, self._Bsub, self._C = A, bu, bd, Bsub, C
        self._lane_states = np.array([m.n_states for m in models], dtype=np.int64)
        self._sigma = np.array([c.sensor.noise_rms for c in configs])  # lanes last
        self._n_states = n
        self.lane_configs = configs

    def reset(self) -> None:
        """Mirror at rest, sample 0, noise streams restarted."""
        self.k = 0
        self._x = np.zeros((self._n_states, self.shape[1], self.shape[0]))
        # made at the first draw: a quiet plant of many lanes never pays for them
        self._gens: list[np.random.Generator] = []
        self._noise_buf = np.zeros((self.shape[0], 0, self.shape[1]))
        self._noise_pos = 0
        self._ar_state = np.zeros((self.shape[1], self.shape[0]))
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
            float(noise_rms) if self.lane_configs is None else np.full(self.shape[0], noise_rms)
        )
        self._noisy = noise_rms > 0

    def noise_block(self, n: int) -> FloatArray:
        """The sensor noise of the next `n` samples, (lanes, axes, n) [rad]; empty without
        noise. The same values as `n` steps would add (for a compiled run of the plant)."""
        lanes, n_axes = self.shape
        if not self._noisy:
            return np.zeros((lanes, n_axes, 0))
        # per lane: (lanes, 1, 1) against (lanes, axes, samples); a scalar as it is
        scale = np.reshape(self._sigma, (-1, 1, 1)) if np.ndim(self._sigma) else self._sigma
        lane_scale = np.reshape(self._sigma, (-1, 1)) if np.ndim(self._sigma) else self._sigma
        out = np.empty((lanes, n_axes, n))
        done = 0
        while done < n:
            self._refill()
            m = min(n - done, self._noise_buf.shape[1] - self._noise_pos)
            w = self._noise_buf[:, self._noise_pos : self._noise_pos + m].transpose(0, 2, 1)
            self._noise_pos += m
            if self._ar:
                state = self._ar_state.T  # (lanes, axes) view of the (axes, lanes) state
                for i in range(m):
                    state = self._colored(state, w[..., i])
                    out[..., done + i] = lane_scale * state
                self._ar_state = np.ascontiguousarray(state.T)
            else:
                np.multiply(scale, w, out=out[..., done : done + m])  # one pass: sigma w
            done += m
        return out

    def lane_matrices(self) -> dict[str, NDArray[np.float64] | NDArray[np.int64]]:
        """The period model lanes last: A (n, n, lanes), bu and bd (n, lanes), C (3, n, lanes)
        (a shared model repeated per lane) and each lane's own state count `states` (the
        padding beyond it is zero), for a compiled run of the plant."""
        lanes = self.shape[0]
        if self.lane_configs is None:
            n = self._A.shape[0]
            return {
                'A': np.ascontiguousarray(np.broadcast_to(self._A[..., None], (n, n, lanes))),
                'bu': np.ascontiguousarray(np.broadcast_to(self._bu[:, 0], (n, lanes))),
                'bd': np.ascontiguousarray(np.broadcast_to(self._bd[:, 0], (n, lanes))),
                'C': np.ascontiguousarray(np.broadcast_to(self._C[..., None], (3, n, lanes))),
                'states': np.full(lanes, n, dtype=np.int64),
            }
        return {
            'A': self._A,
            'bu': np.ascontiguousarray(self._bu[:, 0]),
            'bd': np.ascontiguousarray(self._bd[:, 0]),
            'C': self._C,
            'states': self._lane_states,
        }

    def _refill(self) -> None:
        """A new block of white noise once the last one is used up: (lanes, block, axes),
        each lane's generator filling its own contiguous rows."""
        if self._noise_pos < self._noise_buf.shape[1]:
            return
        n_axes = self.shape[1]
        if not self._gens:
            self._gens = [noise_generator(s) for s in self.seeds]
        buf = np.empty((len(self._gens), _NOISE_BLOCK, n_axes))

        def fill(lanes: range) -> None:
            for j in lanes:
                self._gens[j].standard_normal(out=buf[j])

        workers = _noise_workers(len(self._gens))
        if workers is None:
            fill(range(len(self._gens)))
        else:
            # numpy's generators release the GIL while they draw, and each lane has its
            # own: the same numbers, drawn on every core
            n = len(self._gens)
            parts = [
                range(i * n // _NOISE_THREADS, (i + 1) * n // _NOISE_THREADS)
                for i in range(_NOISE_THREADS)
            ]
            list(workers.map(fill, parts))
        self._noise_buf = buf
        self._noise_pos = 0

    def _colored(self, state: FloatArray, w: FloatArray) -> FloatArray:
        """One sample of the coloured noise's first-order recursion (unit variance), for
        the per-sample step and `noise_block` alike (any layout: the gains are scalars)."""
        out: FloatArray = self._ar * state + self._ar_gain * w
        return out

    def _next_noise(self) -> FloatArray:
        self._refill()
        w = self._noise_buf[:, self._noise_pos].T  # (axes, lanes)
        self._noise_pos += 1
        if self._ar:
            self._ar_state = self._colored(self._ar_state, w)
            return self._sigma * self._ar_state
        out: FloatArray = self._sigma * w
        return out

    def _product(self, M: FloatArray, x: FloatArray) -> FloatArray:
        """M x for every lane and axis: x (states, axes, lanes) -> (rows, axes, lanes)."""
        out: FloatArray
        if self.lane_configs is None:
            out = (M @ x.reshape(x.shape[0], -1)).reshape(-1, *x.shape[1:])
        else:
            out = np.einsum('ijl,jal->ial', M, x)
        return out

    def _observe(self) -> None:
        z = self._product(self._C, self._x)  # (3, axes, lanes)
        y = z[0] + self._next_noise() if self._noisy else z[0]
        if self._q > 0:
            y = self._q * np.round(y / self._q)
        # The outputs (lanes, axes), as every user of the plant has them; the ones a loop
        # does not read are copied out when asked for.
        self.measured: FloatArray = np.ascontiguousarray(y.T)
        self._z = z

    @property
    def measured_clean(self) -> FloatArray:
        """The measurement before noise and quantization [rad], (lanes, axes)."""
        return np.ascontiguousarray(self._z[0].T)

    @property
    def theta(self) -> FloatArray:
        """The true mirror angle [rad], (lanes, axes)."""
        return np.ascontiguousarray(self._z[1].T)

    @property
    def velocity(self) -> FloatArray:
        """The mirror's measured velocity channel [rad/s], (lanes, axes)."""
        return np.ascontiguousarray(self._z[2].T)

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
        lim = self._lim
        # One reduction for the usual sample (finite, within the limit; NaN compares False).
        if not np.maximum.reduce(np.abs(u), None) <= lim:
            if not np.isfinite(u).all():
                u = np.where(np.isfinite(u), u, self.applied)
            sat = np.abs(u) > lim
            if sat.any():
                self.saturated_samples += int(sat.sum())
                u = np.clip(u, -lim, lim)
        self.applied = u
        x = self._product(self._A, self._x)
        # Lanes-last copies: a transposed view would make numpy loop over the axes innermost.
        x += self._bu * np.ascontiguousarray(u.T)
        if disturbance is not None:
            d = np.asarray(disturbance, dtype=float)
            if d.shape == self.shape:
                x += self._bd * np.ascontiguousarray(d.T)
            elif d.shape == (self.config.substeps, *self.shape):
                dt_ = d.transpose(0, 2, 1)  # (substeps, axes, lanes)
                if self.lane_configs is None:
                    x += self._product(self._Bsub, dt_)
                else:
                    x += np.einsum('isl,sal->ial', self._Bsub, dt_)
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
