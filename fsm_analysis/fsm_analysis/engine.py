"""Offline experiment engine: plant + vibration + control law, no ROS.

It composes the same objects the nodes use -- `fsm_control.ModeSwitcher` (the controller
node's law), `fsm_plant_sim.MirrorPlant` (the plant node's physics) and `fsm_vibration`
sources (the vibration node's series) -- at the control rate, vectorized over axes and lanes
(seeds, conditions): one law and one plant object step every lane at once.

Timing of one sample k (the same as the lock-step graph): the plant reports y_k (and the
accelerometer's reading z_k), the law computes u_k from y_k and r_k (and the feedforward
from z_k), the plant applies u_k and d_k and advances to k+1.

The disturbance is given either as input-equivalent volts per sample (`disturbance`, held
over the period: the paper's set-up) or as the base's motion (`base`): then the plant's
`DisturbancePath` makes the disturbance of each period from it (the coupling, its path,
the rotation, the hold within the period) and its `Accelerometer` what the controller
reads of it -- as the plant node does.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import ScenarioError
from fsm_control import ControllerConfig, ModeSwitcher
from fsm_plant_sim import MirrorPlant, PlantConfig
from fsm_plant_sim.accelerometer import Accelerometer
from fsm_plant_sim.disturbance import DisturbancePath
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
    #: The accelerometer's reading at each sample [m/s^2] (zeros without a base motion).
    accel: FloatArray | None = None
    #: The feedforward's share of the command [V] (zeros without feedforward).
    feedforward: FloatArray | None = None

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


@dataclass(frozen=True, kw_only=True)
class BaseMotion:
    """The mirror base's motion of a run, per sample and lane: linear acceleration (x, y)
    [m/s^2] and angular acceleration (about x, y) [rad/s^2] or None, each (n, lanes, 2)."""

    linear: FloatArray
    angular: FloatArray | None = None

    def lanes(self, start: int, stop: int) -> BaseMotion:
        """The motion of lanes [start, stop)."""
        ang = None if self.angular is None else self.angular[:, start:stop]
        return BaseMotion(linear=self.linear[:, start:stop], angular=ang)

    @staticmethod
    def concatenate(parts: Sequence[BaseMotion]) -> BaseMotion:
        """Lanes side by side (a missing rotation counts as zeros)."""
        lin = np.concatenate([p.linear for p in parts], axis=1)
        if all(p.angular is None for p in parts):
            return BaseMotion(linear=lin)
        ang = [np.zeros_like(p.linear) if p.angular is None else p.angular for p in parts]
        return BaseMotion(linear=lin, angular=np.concatenate(ang, axis=1))


def base_motion(
    vibration: VibrationConfig, *, dt: float, n_steps: int, seeds: Sequence[int]
) -> BaseMotion:
    """The mirror base's motion, one vibration source per seed (as the vibration node's)."""
    lin = np.empty((n_steps, len(seeds), 2))
    ang = np.empty((n_steps, len(seeds), 2)) if vibration.rotation_scale > 0 else None
    for j, seed in enumerate(seeds):
        block = VibrationSource(config=_with_seed(vibration, seed), dt=dt, n_axes=2).generate(
            n_steps
        )
        lin[:, j] = block.mirror
        if ang is not None:
            ang[:, j] = block.angular
    return BaseMotion(linear=lin, angular=ang)


def still_base(n_steps: int, lanes: int) -> BaseMotion:
    """A base at rest (the accelerometer then reads its noise only)."""
    return BaseMotion(linear=np.zeros((n_steps, lanes, 2)))


def _with_seed(vibration: VibrationConfig, seed: int) -> VibrationConfig:
    from dataclasses import replace

    return replace(vibration, seed=int(seed))


def _path_of(plant: PlantConfig) -> tuple[object, ...]:
    """What `DisturbancePath` and `Accelerometer` read of a plant config."""
    return (
        plant.coupling,
        plant.coupling_path,
        plant.rotation_coupling,
        plant.disturbance_hold,
        plant.accelerometer,
    )


class Sink(Protocol):
    """What receives each sample of a run (`run_lanes`); arrays of shape (lanes, axes).

    The compiled path delivers blocks of samples instead, to a `block` method with the same
    arrays and a leading sample axis (reference, measured, theta, command, estimate, mode_id,
    disturbance; no feedforward or accelerometer: it runs neither); `TraceRecorder` and
    `montecarlo.LaneStats` have one.

    The engine reuses none of them after the call returns, but a sink that keeps one must
    copy it (the plant's outputs are fresh arrays, the law's estimate is its state).
    """

    def sample(
        self,
        k: int,
        *,
        reference: FloatArray,
        measured: FloatArray,
        theta: FloatArray,
        command: FloatArray,
        estimate: FloatArray,
        mode_id: int,
        accel: FloatArray | None,
        feedforward: FloatArray,
        disturbance: FloatArray | None,
    ) -> None:
        """Sample k: the reference, what the plant reported, what the law commanded, the
        disturbance of period k [V] (None: none)."""


class TraceRecorder:
    """The default sink: every signal of every sample, as a `Trace`."""

    def __init__(
        self,
        *,
        n_steps: int,
        shape: tuple[int, int],
        reference: FloatArray | None,
        disturbance: FloatArray | None,
    ) -> None:
        self.measured = np.empty((n_steps, *shape))
        self.theta = np.empty((n_steps, *shape))
        self.command = np.empty((n_steps, *shape))
        self.estimate = np.empty((n_steps, *shape))
        self.accel = np.zeros((n_steps, *shape))
        self.feedforward = np.zeros((n_steps, *shape))
        self.mode_ids = np.empty(n_steps, dtype=np.int64)
        self.reference = np.zeros((n_steps, *shape)) if reference is None else reference
        self._given = disturbance is not None
        self.disturbance = np.zeros((n_steps, *shape)) if disturbance is None else disturbance

    def sample(
        self,
        k: int,
        *,
        reference: FloatArray,
        measured: FloatArray,
        theta: FloatArray,
        command: FloatArray,
        estimate: FloatArray,
        mode_id: int,
        accel: FloatArray | None,
        feedforward: FloatArray,
        disturbance: FloatArray | None,
    ) -> None:
        """Store sample k."""
        self.measured[k] = measured
        self.theta[k] = theta
        self.command[k] = command
        self.estimate[k] = estimate
        self.mode_ids[k] = mode_id
        if accel is not None:
            self.accel[k] = accel
        self.feedforward[k] = feedforward
        if disturbance is not None and not self._given:
            self.disturbance[k] = disturbance

    def block(
        self,
        k0: int,
        *,
        reference: FloatArray,
        measured: FloatArray,
        theta: FloatArray,
        command: FloatArray,
        estimate: FloatArray,
        mode_id: int,
        disturbance: FloatArray | None,
    ) -> None:
        """Store samples k0, k0 + 1, ... at once (the compiled path's delivery)."""
        del reference, disturbance  # the recorder holds the given arrays already
        k1 = k0 + len(measured)
        self.measured[k0:k1] = measured
        self.theta[k0:k1] = theta
        self.command[k0:k1] = command
        self.estimate[k0:k1] = estimate
        self.mode_ids[k0:k1] = mode_id

    def trace(self, *, dt: float, seeds: Sequence[int]) -> Trace:
        """The run."""
        return Trace(
            dt=dt,
            seeds=tuple(int(s) for s in seeds),
            reference=self.reference,
            measured=self.measured,
            theta=self.theta,
            command=self.command,
            disturbance=self.disturbance,
            estimate=self.estimate,
            mode_ids=self.mode_ids,
            accel=self.accel,
            feedforward=self.feedforward,
        )


def simulate(
    *,
    controller: ControllerConfig,
    plant: PlantConfig,
    n_steps: int,
    seeds: Sequence[int],
    disturbance: FloatArray | None = None,
    base: BaseMotion | None = None,
    reference: FloatArray | None = None,
    schedule: Sequence[tuple[int, str | Mapping[str, object]]] = (),
    n_axes: int = 2,
    progress: Progress | None = None,
    lane_plants: Sequence[PlantConfig] | None = None,
    compiled: bool | None = None,
) -> Trace:
    """Run `n_steps` samples of every lane (one lane per seed) and keep every signal: see
    `run_lanes` for the arguments. A study that needs only a few statistics of many lanes
    gives `run_lanes` its own `Sink` instead (a trace is 8 floats per lane, axis and sample).
    """
    check_steps(n_steps)
    rec = TraceRecorder(
        n_steps=n_steps, shape=(len(seeds), n_axes), reference=reference, disturbance=disturbance
    )
    run_lanes(
        controller=controller,
        plant=plant,
        n_steps=n_steps,
        seeds=seeds,
        sink=rec,
        disturbance=disturbance,
        base=base,
        reference=reference,
        schedule=schedule,
        n_axes=n_axes,
        progress=progress,
        lane_plants=lane_plants,
        compiled=compiled,
    )
    return rec.trace(dt=controller.loop.dt, seeds=seeds)


def _compiled_path(
    wanted: bool | None,
    controller: ControllerConfig,
    schedule: object,
    base: BaseMotion | None,
    disturbance: FloatArray | None,
) -> bool:
    """Whether `run_lanes` takes the compiled kernel (see its `compiled`)."""
    if wanted is False or (wanted is None and os.environ.get('FSM_ENGINE') == 'numpy'):
        return False
    from fsm_analysis import compiled as kernel

    why = kernel.supported(controller, schedule=schedule, base=base, disturbance=disturbance)
    if why is None and not kernel.available():
        why = 'numba is not installed'
    if why is not None and wanted:
        msg = f'the compiled engine cannot run this: {why}'
        raise ScenarioError(msg)
    return why is None


def check_steps(n_steps: int) -> None:
    """A run has at least one sample."""
    if n_steps < 1:
        msg = f'n_steps must be >= 1, got {n_steps}'
        raise ScenarioError(msg)


def run_lanes(
    *,
    controller: ControllerConfig,
    plant: PlantConfig,
    n_steps: int,
    seeds: Sequence[int],
    disturbance: FloatArray | None = None,
    base: BaseMotion | None = None,
    reference: FloatArray | None = None,
    schedule: Sequence[tuple[int, str | Mapping[str, object]]] = (),
    n_axes: int = 2,
    progress: Progress | None = None,
    lane_plants: Sequence[PlantConfig] | None = None,
    sink: Sink,
    compiled: bool | None = None,
) -> None:
    """Run `n_steps` samples of every lane (one lane per seed) with the controller's mode;
    each sample goes to `sink`.

    `schedule` switches the mode (a name) or sets parameters (a mapping of dotted names,
    e.g. `{'feedforward.mode': 'adaptive'}`) at given samples, as a user does with a
    parameter: the change takes effect at that sample (bumpless, `ModeSwitcher.configure`).
    `disturbance` [V] and `base` (the base's motion) are exclusive.
    `lane_plants` gives each lane its own true mirror (`MirrorPlant`'s `lane_configs`;
    `plant` then sets what lanes share); with a `base`, the disturbance path and the
    accelerometer are `plant`'s, so the lanes must not differ there.

    `compiled`: run the whole loop in `fsm_analysis.compiled` (numba; the same equations,
    equal to the numpy path within 1e-12 rad, 10-40 times faster); None (default) does so
    whenever the run is one it covers and numba is installed (`FSM_ENGINE=numpy` turns it
    off), True insists (an error says why it cannot), False runs numpy.
    """
    dt = controller.loop.dt
    check_steps(n_steps)
    lanes = len(seeds)
    shape = (lanes, n_axes)
    for name, arr in (('disturbance', disturbance), ('reference', reference)):
        if arr is not None and arr.shape != (n_steps, *shape):
            msg = f'{name} must have shape {(n_steps, *shape)}, got {arr.shape}'
            raise ScenarioError(msg)
    if base is not None:
        if disturbance is not None:
            msg = 'give the disturbance [V] or the base motion, not both'
            raise ScenarioError(msg)
        for name, arr in (('base.linear', base.linear), ('base.angular', base.angular)):
            if arr is not None and arr.shape != (n_steps, lanes, 2):
                msg = f'{name} must have shape {(n_steps, lanes, 2)}, got {arr.shape}'
                raise ScenarioError(msg)
        if n_axes != 2:
            msg = f'a base motion drives two axes (tip <- x, tilt <- y), got n_axes={n_axes}'
            raise ScenarioError(msg)
        for j, lp in enumerate(lane_plants or ()):
            if _path_of(lp) != _path_of(plant):
                msg = f'lane_plants[{j}] has its own disturbance path: give a disturbance [V]'
                raise ScenarioError(msg)
    ctl = ModeSwitcher(config=controller, shape=shape)
    mir = MirrorPlant(
        config=plant,
        dt=dt,
        n_axes=n_axes,
        seeds=tuple(seeds),
        lane_configs=None if lane_plants is None else tuple(lane_plants),
    )
    if _compiled_path(compiled, controller, schedule, base, disturbance):
        from fsm_analysis import compiled as kernel

        kernel.run(
            law=ctl.law,
            plant=mir,
            n_steps=n_steps,
            reference=reference,
            disturbance=disturbance,
            sink=sink,
            progress=progress,
        )
        return
    path = DisturbancePath(config=plant, dt=dt, lanes=lanes) if base is not None else None
    sensor = (
        Accelerometer(config=plant.accelerometer, dt=dt, seeds=tuple(seeds))
        if base is not None
        else None
    )
    ref = np.zeros((n_steps, *shape)) if reference is None else reference
    switches = dict(schedule)
    tick = max(1, n_steps // 50)
    lin = ang = None
    if base is not None:
        lin, ang = base.linear, base.angular
    for k in range(n_steps):
        if k in switches:
            change = switches[k]
            if isinstance(change, str):
                ctl.switch(change)
            else:
                ctl.configure(ctl.config.with_updates(change))
        y = mir.measured
        z = None
        if sensor is not None:
            z = sensor.reading()
            u = ctl.step(y, ref[k], accel=z)
        else:
            u = ctl.step(y, ref[k])
        law = ctl.law
        # d: the disturbance of the period as recorded; applied: as the plant takes it (with
        # a base motion, one value per sub-step)
        d = applied = None if disturbance is None else disturbance[k]
        if path is not None and lin is not None:
            nxt = min(k + 1, n_steps - 1)
            applied = path.period(
                lin[k], lin[nxt], None if ang is None else ang[k], None if ang is None else ang[nxt]
            )
            d = applied if applied.ndim == 2 else applied.mean(axis=0)
        sink.sample(
            k,
            reference=ref[k],
            measured=y,
            theta=mir.theta,
            command=u,
            estimate=law.disturbance_estimate,
            mode_id=law.mode_id,
            accel=z,
            feedforward=ctl.feedforward.output,
            disturbance=d,
        )
        mir.step(u, applied)
        if sensor is not None and lin is not None:
            sensor.push(lin[k])
        if progress is not None and k % tick == 0:
            progress(k / n_steps)
    if progress is not None:
        progress(1.0)
