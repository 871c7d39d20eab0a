"""PID + disturbance observer (paper section 3.2, Figure 6, equations 6-8).

The observer inverts the nominal compensated plant Gpn (eq. 2) through a low-pass Q:

    dhat = Q Gpn^-1 y - Q v_applied,   c = -dhat

Q Gpn^-1 is proper because Q has relative degree >= 2 (the plant's), so both filters are
realised as continuous transfer functions discretized by Tustin (prewarped at the Q cutoff)
and run as biquad cascades. v_applied is what really drove the compensated plant: the
saturated command plus alpha times the velocity estimate, delayed by the nominal latency L
plus half a sample (the zero-order hold's delay: the mean of taps L and L+1), so that both
filters see the same instants.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from fsm_control.base import ControlLaw, FloatArray, Handover, in_place
from fsm_control.blocks import SosFilter, tustin_sos
from fsm_control.config import LoopConfig, require_number
from fsm_control.errors import ConfigError
from fsm_control.registry import register
from fsm_msgs_py.paramspec import param

QType = Literal['binomial', 'butterworth']


@dataclass(frozen=True, kw_only=True)
class DobConfig:
    """Parameters `dob.*`."""

    q_cutoff_hz: float = param(
        146.8, 'Cutoff of the low-pass Q (default: Ms = 2 rule, tuning.py)', unit='Hz', min=0.0
    )
    q_order: int = param(2, 'Order of Q (>= 2, the relative degree of the plant)', min=2, max=8)
    q_type: QType = param(
        'binomial',
        'Shape of Q: binomial (wq/(s+wq))^n, or butterworth',
        choices=('binomial', 'butterworth'),
    )
    latency_samples: int = param(
        2, 'Nominal total latency of measurement and command, in samples', min=0, max=50
    )

    def __post_init__(self) -> None:
        for name in ('q_cutoff_hz', 'q_order', 'latency_samples'):
            require_number(f'dob.{name}', getattr(self, name))
        if not (math.isfinite(self.q_cutoff_hz) and self.q_cutoff_hz > 0):
            msg = f'dob.q_cutoff_hz must be > 0, got {self.q_cutoff_hz}'
            raise ConfigError(msg)
        if int(self.q_order) != self.q_order or self.q_order < 2:
            msg = f'dob.q_order must be >= 2 (relative degree of the plant), got {self.q_order}'
            raise ConfigError(msg)
        if self.q_order > 8:
            msg = f'dob.q_order must be <= 8, got {self.q_order}'
            raise ConfigError(msg)
        if self.q_type not in ('binomial', 'butterworth'):
            msg = f"dob.q_type must be 'binomial' or 'butterworth', got {self.q_type!r}"
            raise ConfigError(msg)
        if int(self.latency_samples) != self.latency_samples or self.latency_samples < 0:
            msg = f'dob.latency_samples must be an integer >= 0, got {self.latency_samples}'
            raise ConfigError(msg)


def q_filter(config: DobConfig) -> tuple[FloatArray, FloatArray]:
    """Continuous Q(s) as (num, den), unit DC gain."""
    wq = 2.0 * math.pi * config.q_cutoff_hz
    n = int(config.q_order)
    if config.q_type == 'butterworth':
        num, den = signal.butter(n, wq, analog=True)
        return np.atleast_1d(np.asarray(num, float)), np.asarray(den, float)
    return np.array([wq**n]), np.asarray(np.poly(np.full(n, -wq)), float)


def observer_filters(loop: LoopConfig, config: DobConfig) -> tuple[FloatArray, FloatArray]:
    """SOS of Q Gpn^-1 (on the measurement) and of Q (on the applied input)."""
    qn, qd = q_filter(config)
    k = loop.model.gain_rad
    den_pn = np.asarray(loop.model.compensated_den(loop.feedback.alpha))
    f1 = tustin_sos(np.polymul(qn, den_pn) / k, qd, loop.dt, prewarp_hz=config.q_cutoff_hz)
    f2 = tustin_sos(qn, qd, loop.dt, prewarp_hz=config.q_cutoff_hz)
    return f1, f2


@register
class DobLaw(ControlLaw):
    """PID + DOB: c = -dhat with dhat = Q Gpn^-1 y - Q v_applied."""

    mode = 'dob'
    mode_id = 1
    compiled = True
    config_type = DobConfig
    summary = 'PID plus disturbance observer (low-pass Q over the inverse nominal model)'
    config: DobConfig

    @classmethod
    def check(cls, loop: LoopConfig, config: Any) -> None:
        nyquist = 0.5 / loop.dt
        if config.q_cutoff_hz >= nyquist:
            msg = f'dob.q_cutoff_hz must be below the Nyquist frequency {nyquist:g} Hz, got {config.q_cutoff_hz:g}'
            raise ConfigError(msg)

    def _setup(self) -> None:
        f1, f2 = observer_filters(self.loop, self.config)
        self._f1 = SosFilter(f1, self.shape)
        self._f2 = SosFilter(f2, self.shape)
        self._lat = int(self.config.latency_samples)
        self._vbuf = np.zeros((self._lat + 1, *self.shape))
        self._dhat = np.zeros(self.shape)
        # Row views of the delay line (mutated in place only), newest first, and a scratch.
        buf = self._vbuf
        self._shift = [(buf[j], buf[j - 1]) for j in range(self._lat, 0, -1)]
        self._newest = buf[0]
        self._taps = (buf[self._lat - 1], buf[self._lat]) if self._lat > 0 else None
        self._tmp = np.zeros(self.shape)

    def _addon_states(self) -> list[FloatArray]:
        return [self._f1.state, self._f2.state, self._vbuf, self._dhat]

    def addon_coefficients(self) -> dict[str, Any]:
        # the cascades normalized to a0 = 1, as SosFilter runs them
        return {'sos1': self._f1.sos, 'sos2': self._f2.sos, 'latency': self._lat}

    def _kernel_addon(self) -> tuple[FloatArray, ...]:
        n = int(np.prod(self.shape))
        f1, f2 = self._f1.state, self._f2.state
        _, _, _, z, _, sliding = super()._kernel_addon()  # no z or p: the skeleton's scratch
        return (
            in_place(f1, (len(f1), 2, 1, n)),
            in_place(f2, (len(f2), 2, 1, n)),
            in_place(self._vbuf, (self._lat + 1, 1, n)),
            z,
            in_place(self._dhat, (n,)),
            sliding,
        )

    @property
    def disturbance_estimate(self) -> FloatArray:
        return self._dhat

    def _delayed_input(self) -> FloatArray:
        if self._taps is None:
            out: FloatArray = self._newest.copy()  # a half-sample advance is not causal
            return out
        a, b = self._taps
        mean: FloatArray = np.add(a, b, out=self._tmp)  # 0.5 (buf[L-1] + buf[L])
        mean *= 0.5
        return mean

    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        o1 = self._f1.step(y)
        o2 = self._f2.step(self._delayed_input())
        dhat = np.subtract(o1, o2, out=self._dhat)
        c: FloatArray = np.negative(dhat, out=o1)  # c = -dhat (o1 is a fresh array)
        return c

    def _after_command(self, u: FloatArray, v: FloatArray) -> None:
        for dst, src in self._shift:  # oldest first: buf[j] = buf[j - 1]
            dst[...] = src
        newest = self._newest  # buf[0] = u + alpha v
        np.multiply(v, self._alpha, out=newest)
        newest += u

    def _start_addon(self, y: FloatArray, fresh: NDArray[np.bool_]) -> None:
        # A mirror that starts away from zero must not look like a disturbance step: the
        # filters start at their steady state for the first measurement, with dhat = 0.
        states = [s.copy() for s in self._addon_states()]
        w = self._f1.set_steady(y)
        self._f2.set_steady(w)
        self._vbuf[...] = w
        self._dhat[...] = 0.0
        if not fresh.all():
            for s, old in zip(self._addon_states(), states, strict=True):
                np.copyto(s, old, where=~np.broadcast_to(fresh, s.shape))

    def _addon_key(self) -> Hashable:
        # The observer depends on the sample time, the nominal model, alpha and dob.* only:
        # a change of any other parameter (PID gains, another law's section) keeps it running.
        loop = self.loop
        return (type(self), loop.dt, loop.model, loop.feedback.alpha, self.config)

    def _init_addon(self, h: Handover) -> FloatArray:
        if h.y_hist is not None and h.u_hist is not None and h.v_hist is not None:
            n = len(h.y_hist)
            if n > 0 and h.y_hist.shape[1:] == self.shape:
                return self._warm_up(h.y_hist, h.u_hist, h.v_hist)
        # No history: start at the steady state that reproduces the previous compensation.
        target = -h.c
        out1 = self._f1.set_steady(h.y_prev)
        w = out1 - target
        self._f2.set_steady(w)
        self._vbuf[...] = w
        self._dhat[...] = target
        return h.c.copy()

    def _warm_up(self, ys: FloatArray, us: FloatArray, vs: FloatArray) -> FloatArray:
        """Run the observer over the recorded history, as if it had been running all along.

        Before the history the signals are taken as constant (filters at their steady state).
        The observer only filters measured signals, so which law drove the loop does not
        matter; its estimate generally differs from the old law's compensation, and `accept`
        moves the difference into the integrator. scipy's `sosfilt` runs the same transposed
        direct form II recursion as `SosFilter.step`, with the same state layout.
        """
        lat = self._lat
        applied = us + self._alpha * vs  # what drove the compensated plant, per sample
        # pad[j + lat + 1] = applied_j; before the history: the oldest value
        pad = np.concatenate([np.repeat(applied[:1], lat + 1, axis=0), applied])
        n = len(ys)
        x2 = pad[:n] if lat == 0 else 0.5 * (pad[1 : n + 1] + pad[:n])
        self._f1.set_steady(ys[0])
        self._f2.set_steady(x2[0])
        o1, zf1 = signal.sosfilt(self._f1.sos, ys, axis=0, zi=self._f1.state)
        o2, zf2 = signal.sosfilt(self._f2.sos, x2, axis=0, zi=self._f2.state)
        self._f1.state[...] = zf1
        self._f2.state[...] = zf2
        self._vbuf[...] = pad[n : n + lat + 1][::-1]  # buf[i] = applied_{n-1-i}
        self._dhat[...] = o1[-1] - o2[-1]
        c: FloatArray = -self._dhat
        return c
