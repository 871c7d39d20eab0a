"""Offline experiment engine: plant + vibration + control law, no ROS.

It composes the same objects the nodes use -- `fsm_control.ModeSwitcher` (the controller
node's law), `fsm_plant_sim.MirrorPlant` (the plant node's physics) and `fsm_vibration`
sources (the vibration node's series) -- at the control rate, vectorized over axes and lanes
(seeds, conditions): one law and one plant object step every lane at once.

Timing of one sample k (the same as the lock-step graph): the plant reports y_k, the law
computes u_k from y_k and r_k, the plant applies u_k and d_k and advances to k+1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import ScenarioError
from fsm_control import ControllerConfig, ModeSwitcher
from fsm_plant_sim import MirrorPlant, PlantConfig
from fsm_vibration import Coupling, VibrationConfig, VibrationSource

FloatArray = NDArray[np.float64]
Progress = Callable[[float], None]


@dataclass(frozen=True, kw_only=True)
class Trace:
    """Time series of one simulation, arrays of shape (samples, lanes, axes) in SI units."""

    dt: float
    seeds: tuple[int, ...]
    reference: FloatArray
    measured: FloatArray
    theta: FloatArray
    command: FloatArray
    disturbance: FloatArray
    estimate: FloatArray
    #: Mode id in effect at each sample.
    mode_ids: NDArray[np.int64]

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.measured.shape[0])

    @property
    def time_s(self) -> FloatArray:
        """Sample times [s]."""
        return np.arange(self.n_samples, dtype=float) * self.dt

    @property
    def error(self) -> FloatArray:
        """Measured error r - y (what the mirror's sensor sees) [rad]."""
        return self.reference - self.measured

    @property
    def true_error(self) -> FloatArray:
        """True error r - theta [rad]."""
        return self.reference - self.theta


def vibration_disturbance(
    vibration: VibrationConfig,
    coupling: Coupling,
    *,
    dt: float,
    n_steps: int,
    seeds: Sequence[int],
    n_axes: int = 2,
) -> FloatArray:
    """Input-equivalent disturbance [V], shape (n_steps, lanes, axes): one source per seed."""
    out = np.empty((n_steps, len(seeds), n_axes))
    for j, seed in enumerate(seeds):
        src = VibrationSource(config=_with_seed(vibration, seed), dt=dt, n_axes=n_axes)
        block = src.generate(n_steps)
        out[:, j, :] = coupling.disturbance(block.mirror)
    return out


def _with_seed(vibration: VibrationConfig, seed: int) -> VibrationConfig:
    from dataclasses import replace

    return replace(vibration, seed=int(seed))


def simulate(
    *,
    controller: ControllerConfig,
    plant: PlantConfig,
    n_steps: int,
    seeds: Sequence[int],
    disturbance: FloatArray | None = None,
    reference: FloatArray | None = None,
    schedule: Sequence[tuple[int, str]] = (),
    n_axes: int = 2,
    progress: Progress | None = None,
) -> Trace:
    """Run `n_steps` samples of every lane (one lane per seed) with the controller's mode.

    `schedule` switches the mode at given samples, as a user does with a parameter: the
    switch takes effect at that sample (bumpless, `ModeSwitcher.switch`).
    """
    dt = controller.loop.dt
    if n_steps < 1:
        msg = f'n_steps must be >= 1, got {n_steps}'
        raise ScenarioError(msg)
    lanes = len(seeds)
    shape = (lanes, n_axes)
    for name, arr in (('disturbance', disturbance), ('reference', reference)):
        if arr is not None and arr.shape != (n_steps, *shape):
            msg = f'{name} must have shape {(n_steps, *shape)}, got {arr.shape}'
            raise ScenarioError(msg)
    ctl = ModeSwitcher(config=controller, shape=shape)
    mir = MirrorPlant(config=plant, dt=dt, n_axes=n_axes, seeds=tuple(seeds))
    measured = np.empty((n_steps, *shape))
    theta = np.empty((n_steps, *shape))
    command = np.empty((n_steps, *shape))
    estimate = np.empty((n_steps, *shape))
    mode_ids = np.empty(n_steps, dtype=np.int64)
    ref = np.zeros((n_steps, *shape)) if reference is None else reference
    dist = np.zeros((n_steps, *shape)) if disturbance is None else disturbance
    switches = dict(schedule)
    tick = max(1, n_steps // 50)
    law = ctl.law
    for k in range(n_steps):
        if k in switches:
            ctl.switch(switches[k])
            law = ctl.law
        y = mir.measured
        measured[k] = y
        theta[k] = mir.theta
        u = law.step(y, ref[k])
        command[k] = u
        estimate[k] = law.disturbance_estimate
        mode_ids[k] = law.mode_id
        mir.step(u, dist[k] if disturbance is not None else None)
        if progress is not None and k % tick == 0:
            progress(k / n_steps)
    if progress is not None:
        progress(1.0)
    return Trace(
        dt=dt,
        seeds=tuple(int(s) for s in seeds),
        reference=ref,
        measured=measured,
        theta=theta,
        command=command,
        disturbance=dist,
        estimate=estimate,
        mode_ids=mode_ids,
    )
