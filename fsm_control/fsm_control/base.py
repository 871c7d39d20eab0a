"""The one interface of every control law, and the structure the three modes share.

Every mode of the paper has the same skeleton (Figures 3, 6, 7): an outer PID on the error
produces mu, an inner differential feedback subtracts alpha times the velocity estimate, and
the mode adds a compensation c (0 for PID, -dhat for DOB, -dhat - K p for ARC):

    u = sat(mu - alpha * v_hat + c)

A law therefore only implements its compensation (`_compensate`), what it needs after the
command is known (`_after_command`), how it takes over from another mode (`_init_addon`) and
which arrays are its state (`_addon_states`). The base class does the rest: input validation,
the hold of the last good output, saturation, anti-windup, counters, bumpless hand-over and the
exact linear model used by the loop analysis.

Discretization (sample time dt, k = sample index), documented once here:
    velocity   v_k = a_v v_{k-1} + (1 - a_v) (y_k - y_{k-1}) / dt,  a_v = exp(-2 pi f_v dt)
    error      e_k = r_k - y_k
    integral   I_k = I_{k-1} + i dt e_k   (+ back-calculation or conditional integration)
    derivative D_k = d * (a_d D'_{k-1} + (1 - a_d) (e_k - e_{k-1}) / dt)  or  -d * v_k
    PID        mu_k = clamp(p e_k + I_k + D_k)
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_control.blocks import lowpass_pole
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError, ControlError

FloatArray = NDArray[np.float64]

#: Largest |angle| accepted as a measurement or reference [rad]. A fast steering mirror moves
#: milliradians; anything beyond a radian is a broken sensor or message, treated like NaN.
MEASUREMENT_LIMIT = 1.0


@dataclass(frozen=True, kw_only=True)
class NoConfig:
    """Config of a mode that adds no parameters of its own."""


@dataclass(frozen=True, kw_only=True)
class Handover:
    """State passed from one law to the next at a mode switch (or a gain change).

    All arrays have the law's shape. `u_unsat` is the last command before saturation and
    `c` the last compensation; the new law starts from the same PID and velocity states,
    initialises its own compensation from `disturbance` / `c`, and absorbs any remaining
    difference into the integrator, so the command does not jump.
    """

    mode: str
    started: bool
    y_prev: FloatArray
    r_prev: FloatArray
    e_prev: FloatArray
    v: FloatArray
    integ: FloatArray
    dstate: FloatArray
    u: FloatArray
    u_unsat: FloatArray
    c: FloatArray
    mu: FloatArray
    sat: FloatArray
    disturbance: FloatArray


@dataclass(kw_only=True)
class LawStats:
    """Counters a node reports in its diagnostics."""

    steps: int = 0
    rejected_inputs: int = 0
    held_outputs: int = 0
    saturated_samples: int = 0


class ControlLaw(abc.ABC):
    """Base of every control law. Construct with keyword arguments only."""

    #: Registry key, e.g. 'pid'.
    mode: ClassVar[str]
    #: Stable numeric id (published in controller/state).
    mode_id: ClassVar[int]
    #: Dataclass of the law's own parameter section (`<mode>.*`).
    config_type: ClassVar[type[Any]] = NoConfig
    #: One line for help texts.
    summary: ClassVar[str] = ''

    def __init__(
        self, *, loop: LoopConfig, config: Any = None, shape: tuple[int, ...] = (2,)
    ) -> None:
        cfg = self.config_type() if config is None else config
        if not isinstance(cfg, self.config_type):
            msg = f'{self.mode} expects a {self.config_type.__name__}, got {type(cfg).__name__}'
            raise ConfigError(msg)
        self.check(loop, cfg)
        self.loop = loop
        self.config = cfg
        self.shape = tuple(int(n) for n in shape)
        self.dt = loop.dt
        pid = loop.pid
        self._kp = pid.p
        self._ki_dt = pid.i * loop.dt
        self._kd = pid.d
        self._ad = lowpass_pole(pid.d_cutoff_hz, loop.dt)
        self._bd = (1.0 - self._ad) / loop.dt
        self._d_on_velocity = pid.d_source == 'velocity'
        self._aw = pid.antiwindup
        self._kt_dt = pid.effective_tracking_gain() * loop.dt
        self._iclamp = pid.i_clamp
        self._oclamp = pid.output_clamp
        self._av = lowpass_pole(loop.velocity.cutoff_hz, loop.dt)
        self._bv = (1.0 - self._av) / loop.dt
        self._measured_velocity = loop.velocity.source == 'measured'
        self._alpha = loop.feedback.alpha
        self._lim = loop.command_limit
        self._ylim = MEASUREMENT_LIMIT
        self.stats = LawStats()
        self._setup()
        self.reset()

    # -- what a law implements -------------------------------------------------------------

    @classmethod
    def check(cls, loop: LoopConfig, config: Any) -> None:
        """Validate combinations of the loop and the law's section (raise ConfigError)."""

    def _setup(self) -> None:
        """Precompute coefficients and allocate the add-on's state (called once)."""

    def _addon_states(self) -> list[FloatArray]:
        """The add-on's state arrays (mutated in place), in a fixed order."""
        return []

    @abc.abstractmethod
    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        """Compensation c_k added to mu - alpha v (volts)."""

    def _after_command(self, u: FloatArray, v: FloatArray) -> None:
        """Called with the saturated command of this sample."""

    def _init_addon(self, h: Handover) -> FloatArray:
        """Initialise the add-on from a hand-over; return the compensation it now gives."""
        return np.zeros(self.shape)

    def _disable_nonlinear(self) -> None:
        """Remove the add-on's nonlinearities (projection bounds), for linearization."""

    @property
    def disturbance_estimate(self) -> FloatArray:
        """The law's estimate of the input-equivalent disturbance [V] (0 if it has none)."""
        return np.zeros(self.shape)

    # -- the interface -----------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the initial state (as constructed)."""
        shape = self.shape
        self._started = False
        self._y_prev = np.zeros(shape)
        self._r_prev = np.zeros(shape)
        self._e_prev = np.zeros(shape)
        self._v = np.zeros(shape)
        self._integ = np.zeros(shape)
        self._dstate = np.zeros(shape)
        self._u = np.zeros(shape)
        self._u_unsat = np.zeros(shape)
        self._c = np.zeros(shape)
        self._mu = np.zeros(shape)
        self._sat = np.zeros(shape)
        for arr in self._addon_states():
            arr[...] = 0.0

    @property
    def command(self) -> FloatArray:
        """The last command [V] (saturated)."""
        return self._u

    @property
    def velocity_estimate(self) -> FloatArray:
        """The last velocity estimate [rad/s]."""
        return self._v

    @property
    def last_error(self) -> FloatArray:
        """The last error r - y [rad]."""
        return self._e_prev

    def step(
        self,
        measured: ArrayLike,
        reference: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
    ) -> FloatArray:
        """One control period: measured angle and reference [rad] -> command [V].

        Inputs that are NaN, infinite or beyond `MEASUREMENT_LIMIT` are rejected per element:
        that element keeps its last good output and its state is left untouched. The returned
        array is a fresh copy and is always finite and within the command limit.
        """
        y = np.asarray(measured, dtype=float)
        r = np.zeros(self.shape) if reference is None else np.asarray(reference, dtype=float)
        if y.shape != self.shape or r.shape != self.shape:
            msg = f'{self.mode}: expected arrays of shape {self.shape}, got {y.shape} and {r.shape}'
            raise ControlError(msg)
        vel: FloatArray | None = None
        if self._measured_velocity:
            if velocity is None:
                msg = f"{self.mode}: velocity.source is 'measured' but step() got no velocity"
                raise ControlError(msg)
            vel = np.asarray(velocity, dtype=float)
        self.stats.steps += 1
        lim = self._ylim
        ok = np.abs(y).max() <= lim and np.abs(r).max() <= lim
        if vel is not None:
            ok = ok and bool(np.isfinite(vel).all())
        u = self._step(y, r, vel) if ok else self._step_guarded(y, r, vel)
        return u.copy()

    def handover(self) -> Handover:
        """Snapshot of the shared state for the next law (copies)."""
        return Handover(
            mode=self.mode,
            started=self._started,
            y_prev=self._y_prev.copy(),
            r_prev=self._r_prev.copy(),
            e_prev=self._e_prev.copy(),
            v=self._v.copy(),
            integ=self._integ.copy(),
            dstate=self._dstate.copy(),
            u=self._u.copy(),
            u_unsat=self._u_unsat.copy(),
            c=self._c.copy(),
            mu=self._mu.copy(),
            sat=self._sat.copy(),
            disturbance=np.array(self.disturbance_estimate, dtype=float),
        )

    def accept(self, h: Handover) -> None:
        """Take over from another law (any mode, or this mode with other gains), bumplessly."""
        if h.u.shape != self.shape:
            msg = f'hand-over of shape {h.u.shape} to a law of shape {self.shape}'
            raise ControlError(msg)
        self._started = h.started
        for name in ('y_prev', 'r_prev', 'e_prev', 'v', 'integ', 'dstate', 'u', 'u_unsat', 'sat'):
            getattr(self, f'_{name}')[...] = getattr(h, name)
        c_new = self._init_addon(h)
        self._c[...] = c_new
        # What this law would have commanded at the last sample from the state it now holds;
        # the difference to what was really commanded goes into the integrator (bumpless).
        d_term = self._kd * (-self._v if self._d_on_velocity else self._dstate)
        mu = self._kp * self._e_prev + self._integ + d_term
        u_new = mu - self._alpha * self._v + c_new
        self._integ += h.u_unsat - u_new
        self._mu[...] = mu + (h.u_unsat - u_new)

    # -- the shared skeleton -------------------------------------------------------------------

    def _step(self, y: FloatArray, r: FloatArray, vel: FloatArray | None) -> FloatArray:
        if not self._started:
            self._y_prev[...] = y
            self._r_prev[...] = r
            self._e_prev[...] = r - y
            self._started = True
        v = self._av * self._v + self._bv * (y - self._y_prev) if vel is None else vel
        e = r - y
        # Integral term with anti-windup; _sat is the sign of last sample's saturation.
        if self._aw == 'back_calculation':
            self._integ += self._ki_dt * e + self._kt_dt * (self._u - self._u_unsat)
        elif self._aw == 'conditional_integration':
            self._integ += self._ki_dt * e * (self._sat * e <= 0.0)
        else:
            self._integ += self._ki_dt * e
        if self._iclamp < math.inf:
            np.clip(self._integ, -self._iclamp, self._iclamp, out=self._integ)
        if self._d_on_velocity:
            d_term = -self._kd * v
        else:
            self._dstate[...] = self._ad * self._dstate + self._bd * (e - self._e_prev)
            d_term = self._kd * self._dstate
        mu = self._kp * e + self._integ + d_term
        if self._oclamp < math.inf:
            mu = np.clip(mu, -self._oclamp, self._oclamp)
        c = self._compensate(y, mu, v)
        u_unsat = mu - self._alpha * v + c
        lim = self._lim
        u = np.clip(u_unsat, -lim, lim)
        if not math.isfinite(float(np.abs(u_unsat).max())):
            # Unreachable with validated inputs; a last line so that nothing non-finite leaves.
            return self._hold_all()
        self._sat[...] = (u_unsat > lim).astype(float) - (u_unsat < -lim)
        self._after_command(u, v)
        self._y_prev[...] = y
        self._r_prev[...] = r
        self._e_prev[...] = e
        self._v[...] = v
        self._u[...] = u
        self._u_unsat[...] = u_unsat
        self._c[...] = c
        self._mu[...] = mu
        return u

    def _all_states(self) -> list[FloatArray]:
        return [
            self._y_prev,
            self._r_prev,
            self._e_prev,
            self._v,
            self._integ,
            self._dstate,
            self._u,
            self._u_unsat,
            self._c,
            self._mu,
            self._sat,
            *self._addon_states(),
        ]

    def _step_guarded(self, y: FloatArray, r: FloatArray, vel: FloatArray | None) -> FloatArray:
        lim = self._ylim
        bad = ~(np.abs(y) <= lim) | ~(np.abs(r) <= lim)
        if vel is not None:
            bad |= ~np.isfinite(vel)
        self.stats.rejected_inputs += int(bad.sum())
        self.stats.held_outputs += int(bad.sum())
        if not self._started and bad.all():
            return self._u.copy()
        states = self._all_states()
        snapshot = [s.copy() for s in states]
        held = self._u.copy()
        start = self._y_prev if self._started else np.where(bad, 0.0, y)
        y_ok = np.where(bad, start, y)
        r_ok = np.where(bad, self._r_prev if self._started else 0.0, r)
        v_ok = None if vel is None else np.where(bad, self._v, vel)
        u = self._step(y_ok, r_ok, v_ok)
        # Rejected elements: state as before, output held. States with a leading axis
        # (filter banks, delay lines) broadcast the element mask over it.
        for s, old in zip(states, snapshot, strict=True):
            np.copyto(s, old, where=np.broadcast_to(bad, s.shape))
        u = np.where(bad, held, u)
        self._u[...] = u
        return u

    def _hold_all(self) -> FloatArray:
        self.stats.held_outputs += int(np.prod(self.shape))
        held = self._u.copy()
        self.reset()
        self._u[...] = held
        return held

    # -- linearization --------------------------------------------------------------------

    def linear_probe(self) -> ControlLaw:
        """A 1-element copy of this law with every nonlinearity removed (for `lti.linearize`)."""
        probe = type(self)(loop=self.loop, config=self.config, shape=(1,))
        probe._lim = math.inf
        probe._ylim = math.inf
        probe._iclamp = math.inf
        probe._oclamp = math.inf
        probe._kt_dt = 0.0
        probe._aw = 'none'
        probe._started = True
        probe._disable_nonlinear()
        return probe

    def probe_states(self) -> list[FloatArray]:
        """State arrays that carry dynamics in the linear region.

        The saturation flag and the last command do not; the integrator without integral gain
        and the derivative filter without derivative gain are left out too, so that a loop
        without them does not show a spurious (unobservable) pole at z = 1.
        """
        states = [self._y_prev, self._e_prev, self._v]
        if self._ki_dt != 0.0:
            states.append(self._integ)
        if self._kd != 0.0 and not self._d_on_velocity:
            states.append(self._dstate)
        return [*states, *self._addon_states()]
