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
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_control.blocks import lowpass_pole
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError, ControlError

FloatArray = NDArray[np.float64]
# Reductions called directly (ndarray.max/sum go through a Python wrapper: slower on the hot path).
_max_reduce = np.maximum.reduce
_sum_reduce = np.add.reduce

#: Largest |angle| accepted as a measurement or reference [rad]. A fast steering mirror moves
#: milliradians; anything beyond a radian is a broken sensor or message, treated like NaN.
MEASUREMENT_LIMIT = 1.0
#: Largest |velocity| accepted from a velocity sensor (`velocity.source: measured`) [rad/s]:
#: a full radian in 0.1 ms. Beyond it the sample is rejected like a NaN, since such a value
#: would otherwise wind the states up (or overflow the command to inf).
VELOCITY_LIMIT = 1e4
#: Samples of measurement, command and velocity every law keeps for its successor: a law with
#: filters of its own (the DOB's observer) warms them up on this history at a switch, so it
#: starts with the estimate it would have had, had it been running (51 ms at 5 kHz).
HISTORY_SAMPLES = 256
#: The skeleton's state arrays, in the order of the rows of the law's state block (the
#: compiled step, `fsm_control.kernel.step_elements`, indexes them by this order).
STATE_ROWS = (
    'y_prev',
    'r_prev',
    'e_prev',
    'v',
    'integ',
    'dstate',
    'u',
    'u_unsat',
    'sat',
    'mu',
    'c',
    'uff',
    'u_law',
)
#: Anti-windup codes of the compiled step.
ANTIWINDUP_CODES = {'none': 0, 'back_calculation': 1, 'conditional_integration': 2}


def in_place(arr: NDArray[Any], shape: tuple[int, ...]) -> NDArray[Any]:
    """`arr` seen with another shape, never a copy (the compiled step writes through it)."""
    out = arr.view()
    out.shape = shape  # raises if the layout needs a copy
    return out


@dataclass(frozen=True, kw_only=True)
class NoConfig:
    """Config of a mode that adds no parameters of its own."""


@dataclass(frozen=True, kw_only=True)
class Handover:
    """State passed from one law to the next at a mode switch (or a gain change).

    All arrays have the law's shape. `u_unsat` is the last command before saturation and
    `c` the last compensation; the new law starts from the same PID and velocity states,
    initialises its own compensation from `disturbance` / `c` (or from the history), and
    absorbs any remaining difference into the integrator, so the command does not jump.

    `y_hist`, `u_hist`, `v_hist` are the last samples (oldest first, up to `HISTORY_SAMPLES`)
    of the measurement, the command and the velocity estimate. `addon` holds the copies of the
    law's own states and `addon_key` says what they are valid for: a new law whose
    `_addon_key()` equals it continues from them exactly.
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
    y_hist: FloatArray | None = None
    u_hist: FloatArray | None = None
    v_hist: FloatArray | None = None
    addon_key: Hashable = None
    addon: tuple[FloatArray, ...] = ()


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
    #: The law has a compiled step (`fsm_control.kernel`; `use_compiled`).
    compiled: ClassVar[bool] = False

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
        self._vlim = VELOCITY_LIMIT
        self.stats = LawStats()
        # Scratch arrays of the hot path (never state: free between two calls of _step).
        self._t1 = np.zeros(self.shape)
        self._t2 = np.zeros(self.shape)
        self._e = np.zeros(self.shape)
        self._r_zero = np.zeros(self.shape)
        self._r_zero.flags.writeable = False
        self._uff_in: FloatArray | None = None
        # History ring (HISTORY_SAMPLES rows per signal), with a view per row.
        hist = HISTORY_SAMPLES
        self._hist_y = np.zeros((hist, *self.shape))
        self._hist_u = np.zeros((hist, *self.shape))
        self._hist_v = np.zeros((hist, *self.shape))
        self._hist_rows = [(self._hist_y[i], self._hist_u[i], self._hist_v[i]) for i in range(hist)]
        self._hist_i = 0
        self._hist_n = 0
        # The skeleton's states: rows of one block (`STATE_ROWS`), so that the compiled step
        # (`fsm_control.kernel`) updates them in place, in one argument.
        self._block = np.zeros((len(STATE_ROWS), *self.shape))
        row = dict(zip(STATE_ROWS, self._block, strict=True))
        self._y_prev: FloatArray = row['y_prev']
        self._r_prev: FloatArray = row['r_prev']
        self._e_prev: FloatArray = row['e_prev']
        self._v: FloatArray = row['v']
        self._integ: FloatArray = row['integ']
        self._dstate: FloatArray = row['dstate']
        self._u: FloatArray = row['u']
        self._u_unsat: FloatArray = row['u_unsat']
        self._sat: FloatArray = row['sat']
        self._mu: FloatArray = row['mu']
        self._c: FloatArray = row['c']
        self._uff: FloatArray = row['uff']
        self._u_law: FloatArray = row['u_law']
        self._fresh = np.ones(self.shape, dtype=bool)
        self._kernel: Any = None
        self._started = False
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
        """Initialise the add-on from a hand-over; return the compensation it now gives.

        Not called when the hand-over carries add-on states this law can continue from (same
        `_addon_key()`): those are copied and the compensation is the hand-over's `c`.
        """
        return np.zeros(self.shape)

    def _addon_key(self) -> Hashable:
        """What the add-on states are valid for (None: never continue from a hand-over).

        The default is conservative: the same law class with the same loop and section.
        """
        return (type(self), self.loop, self.config)

    def _disable_nonlinear(self) -> None:
        """Remove the add-on's nonlinearities (projection bounds), for linearization."""

    @property
    def disturbance_estimate(self) -> FloatArray:
        """The law's estimate of the input-equivalent disturbance [V] (0 if it has none)."""
        return np.zeros(self.shape)

    def coefficients(self) -> dict[str, Any]:
        """The skeleton's discrete coefficients (what `_step` computes with), for a compiled
        copy of the recursion (`fsm_analysis.compiled`): made here, once."""
        return {
            'kp': self._kp,
            'ki_dt': self._ki_dt,
            'kd': self._kd,
            'ad': self._ad,
            'bd': self._bd,
            'kt_dt': self._kt_dt,
            'i_clamp': self._iclamp,
            'output_clamp': self._oclamp,
            'av': self._av,
            'bv': self._bv,
            'alpha': self._alpha,
            'command_limit': self._lim,
            'measurement_limit': self._ylim,
            'antiwindup': self._aw,
            'd_on_velocity': self._d_on_velocity,
        }

    def addon_coefficients(self) -> dict[str, Any]:
        """The add-on's coefficients (`coefficients`' counterpart; none by default)."""
        return {}

    def _kernel_addon(self) -> tuple[FloatArray, ...]:
        """The add-on's state arrays as the compiled step takes them: (f1, f2, vbuf, z,
        dhat, sliding), views of the law's own arrays (`fsm_control.kernel.step_elements`);
        the ones a law does not have are scratch."""
        n = int(np.prod(self.shape))
        bank = np.zeros((0, 2, 1, n))
        return bank, bank, np.zeros((1, 1, n)), np.zeros(n), np.zeros(n), np.zeros(n)

    def use_compiled(self) -> None:
        """Step with the compiled step from now on (`fsm_control.kernel`: the same step the
        engine's compiled path runs, equal to the numpy one within 1e-12), on the same state
        arrays, so nothing else changes. Imports numba (~0.5 s). A sample with a measured
        velocity still takes the numpy step."""
        if not self.compiled:
            msg = f'mode {self.mode!r} has no compiled step'
            raise ControlError(msg)
        from fsm_control import kernel

        n = int(np.prod(self.shape))
        p, arc, sos1, sos2, lat = kernel.coefficient_arrays(
            self.coefficients(), self.addon_coefficients(), self.mode
        )
        f1, f2, vbuf, z, dhat, sliding = self._kernel_addon()
        self._kernel = (
            kernel.step_elements,
            (
                self.mode_id,
                ANTIWINDUP_CODES[self._aw],
                bool(self._d_on_velocity),
                p,
                arc,
                sos1,
                sos2,
                lat,
                f1,
                f2,
                vbuf,
                in_place(self._block, (len(STATE_ROWS), n)),
                in_place(self._fresh, (n,)),
                z,
                dhat,
                sliding,
            ),
            # The step's inputs (measured, reference, feedforward) are copied into arrays of
            # the law's own: numba compiles one machine code per array type, and a caller's
            # read-only or strided array would compile a second one (10-20 s) mid-run.
            tuple(np.zeros((3, n))),
        )

    @property
    def uses_compiled(self) -> bool:
        """The law steps with the compiled step (`use_compiled`)."""
        return self._kernel is not None

    def _step_compiled(self, y: FloatArray, r: FloatArray) -> FloatArray:
        fn, args, (y_in, r_in, ff_in) = self._kernel
        uff = self._uff_in
        y_in[...] = y.reshape(-1)
        r_in[...] = r.reshape(-1)
        if uff is not None:
            ff_in[...] = uff.reshape(-1)
        held = self._u.copy()
        self._started = True  # the step starts each fresh element itself (`fresh`)
        if not fn(*args, y_in, r_in, ff_in, uff is not None):
            # as `_step`: unreachable with validated inputs; nothing non-finite leaves
            self._u[...] = held
            return self._hold_all()
        self.stats.saturated_samples += int(np.count_nonzero(self._sat))
        self._push_history(y, self._u_law, self._v)
        return self._u

    # -- the interface -----------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the initial state (as constructed)."""
        self._started = False
        self._hist_i = 0
        self._hist_n = 0
        # Elements that have not had a valid sample yet (start-up is per element).
        self._fresh[...] = True
        self._block[...] = 0.0
        for arr in self._addon_states():
            arr[...] = 0.0

    @property
    def command(self) -> FloatArray:
        """The last command [V] (saturated)."""
        return self._u

    @property
    def law_command(self) -> FloatArray:
        """The law's own share of the last applied command [V]: the command less the
        feedforward that was added to it (equal to `command` without feedforward)."""
        return self._u_law

    @property
    def saturated(self) -> bool:
        """The last command hit the limit on some element."""
        return bool(np.any(self._sat))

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
        feedforward: ArrayLike | None = None,
    ) -> FloatArray:
        """One control period: measured angle and reference [rad] -> command [V].

        Inputs that are NaN, infinite or beyond `MEASUREMENT_LIMIT` are rejected per element:
        that element keeps its last good output and its state is left untouched. The returned
        array is a fresh copy and is always finite and within the command limit.

        `feedforward` [V] is added to the law's command before the saturation (a finite array
        of the law's shape; `fsm_control.feedforward`): the law's own states see only their
        share of the applied command (`law_command`), so an observer or ARC's p does not take
        the feedforward for its own doing.
        """
        if feedforward is None:
            self._uff_in = None
        else:
            uff = np.asarray(feedforward, dtype=float)
            if uff.shape != self.shape or not np.all(np.isfinite(uff)):
                msg = f'{self.mode}: feedforward must be finite, of shape {self.shape}'
                raise ControlError(msg)
            self._uff_in = uff
        y = np.asarray(measured, dtype=float)
        r = self._r_zero if reference is None else np.asarray(reference, dtype=float)
        shape = self.shape
        if y.shape != shape or r.shape != shape:
            msg = f'{self.mode}: expected arrays of shape {shape}, got {y.shape} and {r.shape}'
            raise ControlError(msg)
        vel: FloatArray | None = None
        if self._measured_velocity:
            if velocity is None:
                msg = f"{self.mode}: velocity.source is 'measured' but step() got no velocity"
                raise ControlError(msg)
            vel = np.asarray(velocity, dtype=float)
            if vel.shape != shape:
                msg = f'{self.mode}: expected a velocity of shape {shape}, got {vel.shape}'
                raise ControlError(msg)
        self.stats.steps += 1
        lim = self._ylim
        t = self._t1  # scratch, free between two steps
        # NaN compares False, so a NaN anywhere makes the sample go the guarded way.
        ok = _max_reduce(np.abs(y, out=t), None) <= lim
        if reference is not None:
            ok = ok and _max_reduce(np.abs(r, out=t), None) <= lim
        if vel is not None:
            ok = ok and _max_reduce(np.abs(vel, out=t), None) <= self._vlim
        u = self._step(y, r, vel) if ok else self._step_guarded(y, r, vel)
        return u.copy()

    def history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The recorded (y, u, v) samples, oldest first, each of shape (n, *shape) (copies)."""
        n, i = self._hist_n, self._hist_i
        idx = np.arange(i - n, i) % HISTORY_SAMPLES
        return (
            np.take(self._hist_y, idx, axis=0),
            np.take(self._hist_u, idx, axis=0),
            np.take(self._hist_v, idx, axis=0),
        )

    def handover(self) -> Handover:
        """Snapshot of the shared state for the next law (copies)."""
        y_hist, u_hist, v_hist = self.history()
        return Handover(
            mode=self.mode,
            started=self._started,
            y_prev=self._y_prev.copy(),
            r_prev=self._r_prev.copy(),
            e_prev=self._e_prev.copy(),
            v=self._v.copy(),
            integ=self._integ.copy(),
            dstate=self._dstate.copy(),
            u=self._u_law.copy(),
            u_unsat=self._u_unsat - self._uff,
            c=self._c.copy(),
            mu=self._mu.copy(),
            sat=self._sat.copy(),
            disturbance=np.array(self.disturbance_estimate, dtype=float),
            y_hist=y_hist,
            u_hist=u_hist,
            v_hist=v_hist,
            addon_key=self._addon_key(),
            addon=tuple(s.copy() for s in self._addon_states()),
        )

    def accept(self, h: Handover) -> None:
        """Take over from another law (any mode, or this mode with other gains), bumplessly."""
        if h.u.shape != self.shape:
            msg = f'hand-over of shape {h.u.shape} to a law of shape {self.shape}'
            raise ControlError(msg)
        self._started = h.started
        self._fresh[...] = not h.started
        for name in ('y_prev', 'r_prev', 'e_prev', 'v', 'integ', 'dstate', 'u', 'u_unsat', 'sat'):
            getattr(self, f'_{name}')[...] = getattr(h, name)
        self._accept_history(h)
        states = self._addon_states()
        key = self._addon_key()
        if (
            key is not None
            and h.addon_key == key
            and len(h.addon) == len(states)
            and all(a.shape == s.shape for a, s in zip(h.addon, states, strict=True))
        ):
            # The same add-on (only other parameters changed): continue exactly where it was.
            for s, a in zip(states, h.addon, strict=True):
                s[...] = a
            c_new = h.c.copy()
        else:
            c_new = self._init_addon(h)
        self._c[...] = c_new
        # What this law would have commanded at the last sample from the state it now holds;
        # the difference to what was really commanded goes into the integrator (bumpless).
        d_term = self._kd * (-self._v if self._d_on_velocity else self._dstate)
        mu = self._kp * self._e_prev + self._integ + d_term
        u_new = mu - self._alpha * self._v + c_new
        self._integ += h.u_unsat - u_new
        self._mu[...] = mu + (h.u_unsat - u_new)

    def _accept_history(self, h: Handover) -> None:
        self._hist_i = self._hist_n = 0
        if h.y_hist is None or h.u_hist is None or h.v_hist is None:
            return
        n = min(len(h.y_hist), HISTORY_SAMPLES)
        if n == 0 or h.y_hist.shape[1:] != self.shape:
            return
        self._hist_y[:n] = h.y_hist[-n:]
        self._hist_u[:n] = h.u_hist[-n:]
        self._hist_v[:n] = h.v_hist[-n:]
        self._hist_n = n
        self._hist_i = n % HISTORY_SAMPLES

    # -- the shared skeleton -------------------------------------------------------------------

    def _start_addon(self, y: FloatArray, fresh: NDArray[np.bool_]) -> None:
        """First valid sample of the elements in `fresh`: start the add-on at rest at `y`."""

    def _start(self, y: FloatArray, r: FloatArray) -> None:
        """First valid sample of the elements still marked fresh: no velocity/derivative kick."""
        fresh = self._fresh
        self._start_addon(y, fresh)
        if fresh.all():
            self._y_prev[...] = y
            self._r_prev[...] = r
            np.subtract(r, y, out=self._e_prev)
        else:
            np.copyto(self._y_prev, y, where=fresh)
            np.copyto(self._r_prev, r, where=fresh)
            np.copyto(self._e_prev, r - y, where=fresh)
        fresh[...] = False
        self._started = True

    def _step(self, y: FloatArray, r: FloatArray, vel: FloatArray | None) -> FloatArray:
        # The hot path. Every line computes what the docstring's difference equations say, in
        # the same floating-point operation order as the plain expressions in the comments, but
        # in place (states and scratch arrays) to avoid temporaries. Returns the state `_u`.
        if self._kernel is not None and vel is None:
            return self._step_compiled(y, r)
        if not self._started:
            self._start(y, r)
        t1, t2 = self._t1, self._t2
        # v = a_v v + b_v (y - y_prev)   (in place in the state; the old v is not used again)
        v = self._v
        if vel is None:
            np.subtract(y, self._y_prev, out=t1)
            t1 *= self._bv
            v *= self._av
            v += t1
        else:
            v[...] = vel
        e = np.subtract(r, y, out=self._e)
        # Integral term with anti-windup; _sat is the sign of last sample's saturation.
        integ = self._integ
        aw = self._aw
        np.multiply(e, self._ki_dt, out=t1)
        if aw == 'back_calculation':
            # integ += ki_dt e + kt_dt (u - u_unsat)
            np.subtract(self._u, self._u_unsat, out=t2)
            t2 *= self._kt_dt
            t1 += t2
        elif aw == 'conditional_integration':
            # integ += ki_dt e (sat e <= 0)
            np.multiply(self._sat, e, out=t2)
            t1 *= t2 <= 0.0
        integ += t1
        if self._iclamp < math.inf:
            np.minimum(integ, self._iclamp, out=integ)
            np.maximum(integ, -self._iclamp, out=integ)
        if self._d_on_velocity:
            d_term = np.multiply(v, -self._kd, out=t1)
        else:
            # dstate = a_d dstate + b_d (e - e_prev);  D = kd dstate
            ds = self._dstate
            np.subtract(e, self._e_prev, out=t1)
            t1 *= self._bd
            ds *= self._ad
            ds += t1
            d_term = np.multiply(ds, self._kd, out=t1)
        # mu = kp e + integ + D   (written into the state; the old mu is not used again)
        mu = np.multiply(e, self._kp, out=self._mu)
        mu += integ
        mu += d_term
        if self._oclamp < math.inf:
            np.minimum(mu, self._oclamp, out=mu)
            np.maximum(mu, -self._oclamp, out=mu)
        c = self._compensate(y, mu, v)
        # u_unsat = mu - alpha v + c   (the old u_unsat was used by the back-calculation above)
        u_unsat = self._u_unsat
        np.multiply(v, self._alpha, out=t2)
        np.subtract(mu, t2, out=u_unsat)
        u_unsat += c
        uff = self._uff_in
        if uff is not None:
            u_unsat += uff
        if not math.isfinite(_sum_reduce(u_unsat, None)):
            # Unreachable with validated inputs (the sum of finite commands overflows only
            # beyond 1e308 V); a last line so that nothing non-finite leaves.
            return self._hold_all()
        lim = self._lim
        u = self._u
        np.minimum(u_unsat, lim, out=u)
        np.maximum(u, -lim, out=u)
        # sat = +1 / -1 / 0: above / below / within the limit (u_unsat - u is 0 only inside)
        sat = self._sat
        np.subtract(u_unsat, u, out=sat)
        np.sign(sat, out=sat)
        self.stats.saturated_samples += int(np.count_nonzero(sat))
        if uff is None:
            u_law = u
            self._uff[...] = 0.0
        else:
            u_law = np.subtract(u, uff, out=self._u_law)
            self._uff[...] = uff
        self._after_command(u_law, v)
        self._y_prev[...] = y
        self._r_prev[...] = r
        self._e_prev[...] = e
        self._c[...] = c
        if uff is None:
            self._u_law[...] = u
        self._push_history(y, u_law, v)
        return u

    def _push_history(self, y: FloatArray, u_law: FloatArray, v: FloatArray) -> None:
        """This sample's row of the history ring (what a successor law warms up on)."""
        i = self._hist_i
        hy, hu, hv = self._hist_rows[i]
        hy[...] = y
        hu[...] = u_law
        hv[...] = v
        self._hist_i = i + 1 if i + 1 < HISTORY_SAMPLES else 0
        if self._hist_n < HISTORY_SAMPLES:
            self._hist_n += 1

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
            self._uff,
            self._u_law,
            self._fresh,
            *self._addon_states(),
        ]

    def _step_guarded(self, y: FloatArray, r: FloatArray, vel: FloatArray | None) -> FloatArray:
        lim = self._ylim
        bad = ~(np.abs(y) <= lim)
        if r is not self._r_zero:
            bad |= ~(np.abs(r) <= lim)
        if vel is not None:
            bad |= ~(np.abs(vel) <= self._vlim)
        n_bad = int(bad.sum())
        self.stats.rejected_inputs += n_bad
        self.stats.held_outputs += n_bad
        if n_bad == bad.size:
            return self._u.copy()
        states = self._all_states()
        snapshot = [s.copy() for s in states]
        held = self._u.copy()
        saturated = self.stats.saturated_samples
        y_ok = np.where(bad, self._y_prev, y)
        r_ok = np.where(bad, self._r_prev, r)
        v_ok = None if vel is None else np.where(bad, self._v, vel)
        u = self._step(y_ok, r_ok, v_ok)
        good = ~bad
        self.stats.saturated_samples = saturated + int(np.count_nonzero(good & (self._sat != 0)))
        # Rejected elements: state as before (a fresh element stays fresh), output held. States
        # with a leading axis (filter banks, delay lines): copyto broadcasts the element mask.
        for s, old in zip(states, snapshot, strict=True):
            np.copyto(s, old, where=bad)
        self._started = not self._fresh.any()
        u = np.where(bad, held, u)
        self._u[...] = u
        if self._hist_n:
            # The history row of this sample: a rejected element repeats its held values.
            hy, hu, hv = self._hist_rows[self._hist_i - 1]
            np.copyto(hy, self._y_prev, where=bad)
            np.copyto(hu, self._u, where=bad)
            np.copyto(hv, self._v, where=bad)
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
        probe._vlim = math.inf
        probe._iclamp = math.inf
        probe._oclamp = math.inf
        probe._kt_dt = 0.0
        probe._aw = 'none'
        probe._started = True
        probe._fresh[...] = False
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
