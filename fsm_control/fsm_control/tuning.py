"""Design rules: how every gain of the paper scenario is set (none is fitted to a result).

1. Differential feedback: alpha raises the mirror's damping ratio to 0.7 (paper section 2.2).
2. PID: MIGO (Astrom & Hagglund, *Advanced PID Control*, 2006): maximise the integral gain --
   which minimises the integrated error under load disturbances -- subject to a maximum
   sensitivity Ms <= 1.4 of the complete discrete loop (latency, filters, feedback included).
3. Add-ons (DOB's Q cutoff; ARC's K with Gamma = K^2/(4 Jn), the critically damped error
   dynamics Jn p'' + K p' + Gamma p = -d'): raise the add-on's bandwidth from zero until the
   complete loop reaches the classical robustness limit Ms = 2 (gain margin >= 6 dB, phase
   margin >= 29 deg) -- the first crossing, so every smaller setting is admissible too.
4. ARC bounds: d_M = -d_m = the command limit (no larger disturbance can be rejected anyway).

Both add-ons get the same rule, so their comparison is a prediction of the structures.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize

from fsm_control.config import LoopConfig, PidConfig
from fsm_control.errors import ConfigError
from fsm_control.laws.dob import QType
from fsm_control.loop_analysis import LoopAnalysis
from fsm_control.lti import DiscreteSS
from fsm_control.registry import create

#: Maximum sensitivity of the PID baseline (MIGO's recommended robust value).
PID_MS = 1.4
#: Classical robustness limit the add-ons may use.
ADDON_MS = 2.0
_GRID = np.geomspace(1.0, 2499.0, 700)


def peak_sensitivity(
    mode: str, loop: LoopConfig, plant: DiscreteSS, config: Any = None, f_hz: np.ndarray = _GRID
) -> float:
    """Ms of the complete loop of `mode`; inf if the closed loop is unstable."""
    an = LoopAnalysis.of(create(mode, loop=loop, config=config, shape=(1,)), plant)
    if not an.stable:
        return math.inf
    f = f_hz[f_hz < 0.5 / loop.dt]
    return float(np.max(1.0 / np.abs(1.0 + an.loop_gain(f))))


def _with_pid(loop: LoopConfig, p: float, i: float, d: float) -> LoopConfig:
    return dataclasses.replace(loop, pid=dataclasses.replace(loop.pid, p=p, i=i, d=d))


def migo_pid(loop: LoopConfig, plant: DiscreteSS, *, ms: float = PID_MS) -> PidConfig:
    """PID gains (p, i, d) by MIGO; filters and anti-windup are kept from `loop.pid`."""

    def ok(p: float, i: float, d: float) -> bool:
        return peak_sensitivity('pid', _with_pid(loop, p, i, d), plant) <= ms

    def i_max(p: float, d: float) -> float:
        if not ok(p, 0.0, d):
            return 0.0
        lo, hi = 1.0, 1e9
        for _ in range(32):
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if ok(p, mid, d) else (lo, mid)
        return lo

    best = (0.0, 1.0, 0.0)
    for p in np.geomspace(30.0, 1e4, 14):
        for d in (0.0, *np.geomspace(0.01, 10.0, 10)):
            i = i_max(float(p), float(d))
            if i > best[0]:
                best = (i, float(p), float(d))
    if best[0] <= 1.0:
        msg = f'no PID reaches Ms <= {ms} on this plant'
        raise ConfigError(msg)
    x0 = [math.log(best[1]), math.log(max(best[2], 1e-3))]
    res = optimize.minimize(
        lambda x: -i_max(math.exp(x[0]), math.exp(x[1])),
        x0,
        method='Nelder-Mead',
        options={'xatol': 0.01, 'fatol': 1.0, 'maxiter': 80},
    )
    p, d = (math.exp(res.x[0]), math.exp(res.x[1])) if -res.fun > best[0] else (best[1], best[2])
    return dataclasses.replace(loop.pid, p=p, i=i_max(p, d), d=d)


def first_crossing(admissible: Callable[[float], bool], grid: np.ndarray) -> float:
    """Largest x such that every grid point up to x is admissible (refined by bisection)."""
    prev = None
    for x in grid:
        if not admissible(float(x)):
            break
        prev = float(x)
    else:
        return float(grid[-1])
    if prev is None:
        msg = 'even the smallest setting violates the robustness bound'
        raise ConfigError(msg)
    lo, hi = prev, float(x)
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if admissible(mid) else (lo, mid)
    return lo


@dataclass(frozen=True, kw_only=True)
class AddonDesign:
    """Result of the add-on rule: the config and the knob value it found."""

    config: Any
    knob: str
    value: float


def design_dob(
    loop: LoopConfig,
    plant: DiscreteSS,
    *,
    ms: float = ADDON_MS,
    q_order: int = 2,
    q_type: QType = 'binomial',
    latency_samples: int = 2,
) -> AddonDesign:
    """Largest Q cutoff (first crossing of Ms = `ms`)."""
    from fsm_control.laws.dob import DobConfig

    def cfg(fq: float) -> DobConfig:
        return DobConfig(
            q_cutoff_hz=fq,
            q_order=q_order,
            q_type=q_type,
            latency_samples=latency_samples,
        )

    nyq = 0.5 / loop.dt
    grid = np.geomspace(2.0, 0.9 * nyq, 48)
    fq = first_crossing(lambda f: peak_sensitivity('dob', loop, plant, cfg(f)) <= ms, grid)
    return AddonDesign(config=cfg(fq), knob='q_cutoff_hz', value=fq)


def design_arc(
    loop: LoopConfig, plant: DiscreteSS, *, ms: float = ADDON_MS, d_bound: float | None = None
) -> AddonDesign:
    """Largest K with Gamma = K^2/(4 Jn) (first crossing of Ms = `ms`)."""
    from fsm_control.laws.arc import ArcConfig, arc_model

    bound = loop.command_limit if d_bound is None else d_bound
    jn = arc_model(loop, ArcConfig())[0]

    def cfg(k: float) -> ArcConfig:
        return ArcConfig(k=k, gamma=k * k / (4.0 * jn), d_min=-bound, d_max=bound)

    grid = np.geomspace(1e-3, 50.0, 48)
    k = first_crossing(lambda k: peak_sensitivity('arc', loop, plant, cfg(k)) <= ms, grid)
    return AddonDesign(config=cfg(k), knob='k', value=k)
