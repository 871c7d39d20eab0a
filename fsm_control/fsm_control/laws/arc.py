"""PID + adaptive robust control (paper section 4, Figure 7, equations 11-17).

With the nominal model Jn th'' + Bn th' + Cn th = u + d (eq. 9/10, here the compensated
plant of eq. 2 unless `arc.model` is 'raw'), the switching-function-like quantity

    p = v_hat + lambda y - (1/Jn) int mu + (Cn/Jn) int y,     lambda = Bn / Jn   (eq. 11)

obeys Jn p' = u + d - mu (eq. 12). The law (eq. 13) is u = mu - dhat - K p, and the
adaptation (eq. 16) dhat' = Gamma p with the discontinuous projection onto [d_m, d_M].

Discretization: the integral z of (Cn y - mu)/Jn by backward Euler (it includes sample k);
p_k = v_k + lambda y_k + z_k; c_k = -dhat_k - K p_k; then
dhat_{k+1} = clip(dhat_k + Gamma dt p_k, d_m, d_M). The clip is the discrete form of the
projection: it freezes dhat at a bound while p pushes outward (eq. 16) and also stops the
one-step overshoot a plain Euler update would make, so dhat stays in [d_m, d_M] always.

Saturation: eq. 12 assumes the computed command is applied. When the limit cuts it, unless
`pid.antiwindup` is 'none', z integrates the PID force the applied command stands for,
mu + (u - u_unsat), so Jn p' = d - dhat - K p still holds and neither p nor dhat winds up
(as written, a long saturation drives dhat to its bound). Within the limit this is the
paper's law exactly.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fsm_control.base import ControlLaw, FloatArray, Handover, in_place
from fsm_control.config import LoopConfig, require_number
from fsm_control.errors import ConfigError
from fsm_control.registry import register
from fsm_msgs_py.paramspec import param

ArcModel = Literal['compensated', 'raw']


@dataclass(frozen=True, kw_only=True)
class ArcConfig:
    """Parameters `arc.*`."""

    k: float = param(
        0.7445,
        'Robust feedback gain K of u_s = -K p (eq. 13); default: Ms = 2 rule',
        unit='V s/rad',
        min=0.0,
    )
    gamma: float = param(
        63.06, 'Adaptation gain Gamma of eq. 16; default K^2/(4 Jn)', unit='V/rad', min=0.0
    )
    d_min: float = param(-10.0, 'Lower bound d_m of the disturbance (eq. 14)', unit='V')
    d_max: float = param(10.0, 'Upper bound d_M of the disturbance (eq. 14)', unit='V')
    model: ArcModel = param(
        'compensated',
        'Nominal model Jn, Bn, Cn: compensated (with the velocity feedback, eq. 2) or raw (eq. 1)',
        choices=('compensated', 'raw'),
    )

    def __post_init__(self) -> None:
        for name in ('k', 'gamma', 'd_min', 'd_max'):
            value = getattr(self, name)
            require_number(f'arc.{name}', value)
            if not math.isfinite(value):
                msg = f'arc.{name} must be finite, got {value}'
                raise ConfigError(msg)
        if not self.k > 0:
            msg = f'arc.k must be > 0 (eq. 13 needs K > 0), got {self.k:g}'
            raise ConfigError(msg)
        if not self.gamma > 0:
            msg = f'arc.gamma must be > 0 (eq. 16 needs Gamma > 0), got {self.gamma:g}'
            raise ConfigError(msg)
        if not self.d_min < self.d_max:
            msg = f'arc.d_min must be < arc.d_max, got {self.d_min:g} >= {self.d_max:g}'
            raise ConfigError(msg)
        if self.model not in ('compensated', 'raw'):
            msg = f"arc.model must be 'compensated' or 'raw', got {self.model!r}"
            raise ConfigError(msg)


def arc_model(loop: LoopConfig, config: ArcConfig) -> tuple[float, float, float]:
    """(Jn, Bn, Cn) the law uses."""
    alpha = loop.feedback.alpha if config.model == 'compensated' else 0.0
    return loop.model.jbc(alpha)


@register
class ArcLaw(ControlLaw):
    """PID + ARC: c = -dhat - K p, dhat' = Gamma p projected onto [d_m, d_M]."""

    mode = 'arc'
    mode_id = 2
    compiled = True
    config_type = ArcConfig
    summary = 'PID plus adaptive robust control (sliding-like p, adaptive dhat with projection)'
    config: ArcConfig

    @classmethod
    def check(cls, loop: LoopConfig, config: Any) -> None:
        if config.d_max <= -loop.command_limit or config.d_min >= loop.command_limit:
            msg = (
                f'[arc.d_min, arc.d_max] = [{config.d_min:g}, {config.d_max:g}] V lies outside '
                f'the command range +-{loop.command_limit:g} V'
            )
            raise ConfigError(msg)

    def _setup(self) -> None:
        jn, bn, cn = arc_model(self.loop, self.config)
        self._lam = bn / jn
        self._cn = cn
        self._cz = self.dt * cn / jn
        self._cmu = self.dt / jn
        self._k = self.config.k
        self._g_dt = self.config.gamma * self.dt
        self._dmin = self.config.d_min
        self._dmax = self.config.d_max
        self._aw_z = self.loop.pid.antiwindup != 'none'
        self._z = np.zeros(self.shape)
        self._dhat = np.zeros(self.shape)
        self._p = np.zeros(self.shape)
        self._t1 = np.zeros(self.shape)
        self._t2 = np.zeros(self.shape)

    def _addon_states(self) -> list[FloatArray]:
        return [self._z, self._dhat]

    def addon_coefficients(self) -> dict[str, Any]:
        return {
            'lam': self._lam,
            'cz': self._cz,
            'cmu': self._cmu,
            'k': self._k,
            'g_dt': self._g_dt,
            'd_min': self._dmin,
            'd_max': self._dmax,
            'antiwindup_z': 1.0 if self._aw_z else 0.0,
        }

    def _kernel_addon(self) -> tuple[FloatArray, ...]:
        n = int(np.prod(self.shape))
        f1, f2, vbuf, *_ = super()._kernel_addon()  # no filters: the skeleton's scratch
        return (
            f1,
            f2,
            vbuf,
            in_place(self._z, (n,)),
            in_place(self._dhat, (n,)),
            in_place(self._p, (n,)),
        )

    def reset(self) -> None:
        super().reset()
        self._dhat[...] = min(max(0.0, self._dmin), self._dmax)
        self._p[...] = 0.0

    @property
    def disturbance_estimate(self) -> FloatArray:
        return self._dhat

    @property
    def sliding_variable(self) -> FloatArray:
        """p of eq. 11 at the last sample [rad/s]."""
        return self._p

    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        t1, t2 = self._t1, self._t2
        z = self._z  # z += cz y - cmu mu
        np.multiply(y, self._cz, out=t1)
        np.multiply(mu, self._cmu, out=t2)
        t1 -= t2
        z += t1
        p = y * self._lam  # p = v + lambda y + z
        p += v
        p += z
        c = np.negative(self._dhat)  # c = -dhat - K p
        np.multiply(p, self._k, out=t1)
        c -= t1
        dhat = self._dhat  # dhat = clip(dhat + Gamma dt p, d_m, d_M)
        np.multiply(p, self._g_dt, out=t1)
        dhat += t1
        np.maximum(dhat, self._dmin, out=dhat)
        np.minimum(dhat, self._dmax, out=dhat)
        self._p[...] = p  # in place: the compiled step writes the same array
        return c

    def _after_command(self, u: FloatArray, v: FloatArray) -> None:
        # Anti-windup of z (and through p of dhat): integrate the PID force the applied
        # command corresponds to, mu + (u - u_unsat), instead of mu. Without it a saturated
        # command leaves Jn p' = u_sat - u_unsat + ..., p runs away and dhat adapts to the
        # shortfall (to its bound), which comes back as an overshoot after the saturation.
        # Inside the limit u == u_unsat and nothing changes (the paper's law exactly).
        if self._aw_z:
            t1 = self._t1
            # the shortfall of the whole command (a feedforward's share cancels out of it)
            np.subtract(self._u, self._u_unsat, out=t1)
            t1 *= self._cmu
            self._z -= t1

    def _start_addon(self, y: FloatArray, fresh: NDArray[np.bool_]) -> None:
        # Start on the sliding surface (p = 0 with zero velocity), so a mirror that starts
        # away from zero gets no K * lambda * y kick at the first sample.
        np.copyto(self._z, -self._lam * y, where=fresh)

    def _init_addon(self, h: Handover) -> FloatArray:
        # Start at ARC's equilibrium: there the PID holds the static force mu = Cn y of the
        # nominal model (z' = (Cn y - mu)/Jn = 0) and dhat the disturbance. The previous law
        # applied integ + c beyond the fast PID terms, so dhat = Cn y - integ - c; `accept`
        # then leaves Cn y in the integrator (0 at rest at the origin). Starting from -c alone
        # would leave the integrator's share of the disturbance in mu, and z would ramp it
        # into K p: a transient of the size of the disturbance.
        target = self._cn * h.y_prev - h.integ - h.c
        self._dhat[...] = np.clip(target, self._dmin, self._dmax)
        # p = 0 at the hand-over sample: start on the "sliding surface".
        self._z[...] = -(h.v + self._lam * h.y_prev)
        self._p[...] = 0.0
        return -self._dhat.copy()

    def _addon_key(self) -> Hashable:
        # z and dhat depend on the sample time, the model (Jn, Bn, Cn) and arc.* only.
        loop = self.loop
        return (type(self), loop.dt, loop.model, loop.feedback.alpha, self.config)

    def _disable_nonlinear(self) -> None:
        self._dmin, self._dmax = -math.inf, math.inf
