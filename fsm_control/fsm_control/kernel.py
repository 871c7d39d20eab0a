"""The compiled step of PID, DOB and ARC (numba): one element's sample, written once.

`law_sample` is the recursion of `ControlLaw._step` (`base.py`) with the add-ons of
`laws/dob.py` and `laws/arc.py` for one element (one axis of one mirror), in the operation
order of the numpy code, on scalars. Two callers run it:

- `step_elements`: one sample of every element of a law, on the law's own state arrays
  (in place). `ControlLaw.use_compiled` makes a law step this way; the controller node does
  so unless `law_engine` is numpy.
- `fsm_analysis._kernel.run_block`: the engine's whole closed loop (law and plant, many lanes,
  blocks of samples), which inlines it.

So the node and the engine run the same compiled step; `tests/fsm_analysis/test_compiled.py`
and `tests/fsm_control/test_kernel.py` hold it equal to the numpy law within 1e-12.
Coefficients come from the law objects (`ControlLaw.coefficients`, `addon_coefficients`).

Importing this module imports numba (~0.5 s); the machine code is compiled on the first use
on a machine (~10 s) and loaded from numba's cache afterwards. numba checks the cache of a
function against its own file only; the engine's kernel (`fsm_analysis/_kernel.py`), which
inlines `law_sample`, keeps this file's digest beside its cache and drops its machine code
when the digest differs, so an edit here recompiles it too.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from fsm_control.base import STATE_ROWS

FloatArray = NDArray[np.float64]

# TBB (the `tbb` wheel): safe when several threads run the engine and in processes forked
# after a run (experiment's process pool, Dask); GNU OpenMP's pool breaks a forked child.
numba.config.THREADING_LAYER = 'safe'  # type: ignore[attr-defined]

#: Order of the skeleton's coefficients (`ControlLaw.coefficients`) and of ARC's.
SKELETON = (
    'kp',
    'ki_dt',
    'kd',
    'ad',
    'bd',
    'kt_dt',
    'i_clamp',
    'output_clamp',
    'av',
    'bv',
    'alpha',
    'command_limit',
    'measurement_limit',
)
ARC = ('lam', 'cz', 'cmu', 'k', 'g_dt', 'd_min', 'd_max', 'antiwindup_z')
# `step_elements` indexes the state block by position.
if STATE_ROWS != (
    'y_prev', 'r_prev', 'e_prev', 'v', 'integ', 'dstate', 'u', 'u_unsat', 'sat', 'mu', 'c',
    'uff', 'u_law',
):  # fmt: skip
    msg = f'fsm_control.kernel indexes another state block than {STATE_ROWS}'
    raise ImportError(msg)


def coefficient_arrays(
    coefficients: dict[str, object], addon: dict[str, object], mode: str
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int]:
    """(skeleton, ARC, sos1, sos2, latency) as the compiled step takes them."""
    p = np.array([coefficients[k] for k in SKELETON], dtype=float)
    arc = np.zeros(len(ARC))
    sos1 = sos2 = np.zeros((0, 6))
    lat = 0
    if mode == 'arc':
        arc = np.array([addon[k] for k in ARC], dtype=float)
    elif mode == 'dob':
        sos1 = np.ascontiguousarray(addon['sos1'], dtype=float)
        sos2 = np.ascontiguousarray(addon['sos2'], dtype=float)
        lat = int(addon['latency'])  # type: ignore[call-overload]
    return p, arc, sos1, sos2, lat


@numba.njit(cache=True, inline='always')
def sos_step(sos: FloatArray, st: FloatArray, a: int, lane: int, x: float) -> float:
    """One sample of a biquad cascade (`fsm_control.blocks.SosFilter.step`, same order)."""
    for i in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[i, 0], sos[i, 1], sos[i, 2], sos[i, 4], sos[i, 5]
        o = x * b0 + st[i, 0, a, lane]
        st[i, 0, a, lane] = x * b1 - o * a1 + st[i, 1, a, lane]
        st[i, 1, a, lane] = x * b2 - o * a2
        x = o
    return x


@numba.njit(cache=True, inline='always')
def sos_steady(sos: FloatArray, st: FloatArray, a: int, lane: int, x: float) -> float:
    """The cascade at its steady state for a constant `x` (`SosFilter.set_steady`)."""
    for i in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[i, 0], sos[i, 1], sos[i, 2], sos[i, 4], sos[i, 5]
        g = (b0 + b1 + b2) / (1.0 + a1 + a2)
        o = g * x
        st[i, 1, a, lane] = b2 * x - a2 * o
        st[i, 0, a, lane] = b1 * x - a1 * o + st[i, 1, a, lane]
        x = o
    return x


@numba.njit(cache=True, inline='always')
def law_sample(
    mode: int,
    aw: int,
    d_on_v: bool,
    p: tuple[float, ...],
    arc: tuple[float, ...],
    sos1: FloatArray,
    sos2: FloatArray,
    lat: int,
    f1: FloatArray,
    f2: FloatArray,
    vbuf: FloatArray,
    a: int,
    lane: int,
    y_prev: float,
    r_prev: float,
    e_prev: float,
    v: float,
    integ: float,
    ds: float,
    u: float,
    u_unsat: float,
    sat: float,
    z: float,
    dhat: float,
    fresh: bool,
    y: float,
    r: float,
    uff: float,
    has_ff: bool,
) -> tuple[float, ...]:
    """One sample of one element: (y_prev, r_prev, e_prev, v, integ, dstate, u, u_unsat,
    sat, z, dhat, mu, c, u_law, still fresh, ARC's p, whether it stepped), the flags as 1.0 /
    0.0; the state comes in as the first 11 of these, one argument each (mu, c and u_law are
    outputs only: a caller keeps them when the element stepped). Fewer than 30 arguments: a
    longer call compiles to a star-args call, which numba cannot inline. `p` and `arc` the coefficients (`SKELETON`, `ARC`) as tuples, so that they stay
    in registers. The filter banks `f1`, `f2` (sections, 2, axes, lanes) and the delay line `vbuf`
    (taps, axes, lanes) are updated in place at [.., a, lane]. A rejected input (NaN, beyond
    the measurement limit) leaves everything as it was: the output is held.
    """
    # Scalars in, one flat tuple of floats out, read by index: numba's parfor analysis of a
    # prange caller that inlines this takes nested or unpacked tuples for array shapes.
    # outputs only (what the caller keeps of a sample that stepped)
    mu = 0.0
    c = 0.0
    u_law = 0.0
    pp = 0.0
    stepped = False
    kp = p[0]
    ki_dt = p[1]
    kd = p[2]
    ad = p[3]
    bd = p[4]
    kt_dt = p[5]
    iclamp = p[6]
    oclamp = p[7]
    av = p[8]
    bv = p[9]
    alpha = p[10]
    lim = p[11]
    ylim = p[12]
    # NaN compares False: a bad input goes the guarded way (output held)
    if abs(y) <= ylim and abs(r) <= ylim:
        stepped = True
        if fresh:
            if mode == 2:
                z = -arc[0] * y
            elif mode == 1:
                w = sos_steady(sos1, f1, a, lane, y)
                sos_steady(sos2, f2, a, lane, w)
                for j in range(lat + 1):
                    vbuf[j, a, lane] = w
                dhat = 0.0
            y_prev = y
            r_prev = r
            e_prev = r - y
            fresh = False
        v = v * av + (y - y_prev) * bv
        e = r - y
        t1 = e * ki_dt
        if aw == 1:
            t1 = t1 + (u - u_unsat) * kt_dt
        elif aw == 2:
            t1 = t1 * (1.0 if sat * e <= 0.0 else 0.0)
        integ = integ + t1
        if iclamp < math.inf:
            integ = max(min(integ, iclamp), -iclamp)
        if d_on_v:
            d_term = v * -kd
        else:
            ds = ds * ad + (e - e_prev) * bd
            d_term = ds * kd
        mu = e * kp + integ + d_term
        if oclamp < math.inf:
            mu = max(min(mu, oclamp), -oclamp)
        if mode == 2:
            lam = arc[0]
            cz = arc[1]
            cmu = arc[2]
            karc = arc[3]
            g_dt = arc[4]
            dmin = arc[5]
            dmax = arc[6]
            z = z + (y * cz - mu * cmu)
            pp = y * lam + v + z
            c = -dhat - pp * karc
            dhat = min(max(dhat + pp * g_dt, dmin), dmax)
        elif mode == 1:
            o1 = sos_step(sos1, f1, a, lane, y)
            if lat == 0:
                w2 = vbuf[0, a, lane]
            else:
                w2 = (vbuf[lat - 1, a, lane] + vbuf[lat, a, lane]) * 0.5
            dhat = o1 - sos_step(sos2, f2, a, lane, w2)
            c = -dhat
        else:
            c = 0.0
        u_unsat = mu - v * alpha + c
        if has_ff:
            u_unsat = u_unsat + uff
        u = max(min(u_unsat, lim), -lim)
        diff = u_unsat - u
        sat = 1.0 if diff > 0.0 else (-1.0 if diff < 0.0 else 0.0)
        u_law = u - uff if has_ff else u
        if mode == 2 and arc[7] != 0.0:
            z = z - (u - u_unsat) * arc[2]
        elif mode == 1:
            for j in range(lat, 0, -1):
                vbuf[j, a, lane] = vbuf[j - 1, a, lane]
            vbuf[0, a, lane] = v * alpha + u_law
        y_prev = y
        r_prev = r
        e_prev = e
    return (
        y_prev, r_prev, e_prev, v, integ, ds, u, u_unsat, sat, z, dhat, mu, c, u_law,
        1.0 if fresh else 0.0, pp, 1.0 if stepped else 0.0,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def step_elements(
    mode: int,
    aw: int,
    d_on_v: bool,
    p: FloatArray,
    arc: FloatArray,
    sos1: FloatArray,
    sos2: FloatArray,
    lat: int,
    f1: FloatArray,
    f2: FloatArray,
    vbuf: FloatArray,
    st: FloatArray,
    fresh: NDArray[np.bool_],
    z: FloatArray,
    dhat: FloatArray,
    sliding: FloatArray,
    y: FloatArray,
    r: FloatArray,
    uff: FloatArray,
    has_ff: bool,
) -> bool:
    """One sample of every element of a law, in place on its state: `st` the state block
    (STATE_ROWS, elements), `fresh`, ARC's `z` / `dhat` / `sliding` (p) or DOB's `dhat`
    (elements), `f1`, `f2`, `vbuf` as `law_sample` takes them with one axis. Returns False
    when a command before saturation is not finite (the caller then holds every output)."""
    ok = True
    pt = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12])
    at = (arc[0], arc[1], arc[2], arc[3], arc[4], arc[5], arc[6], arc[7])
    for i in range(y.shape[0]):
        o = law_sample(
            mode, aw, d_on_v, pt, at, sos1, sos2, lat, f1, f2, vbuf, 0, i,
            st[0, i], st[1, i], st[2, i], st[3, i], st[4, i], st[5, i], st[6, i], st[7, i],
            st[8, i], z[i], dhat[i], fresh[i], y[i], r[i], uff[i], has_ff,
        )  # fmt: skip
        stepped = o[16] != 0.0
        if not stepped:
            continue
        if not math.isfinite(o[7]):
            ok = False
        # back into the block, in STATE_ROWS order (z and dhat are the add-on's own arrays)
        st[0, i] = o[0]
        st[1, i] = o[1]
        st[2, i] = o[2]
        st[3, i] = o[3]
        st[4, i] = o[4]
        st[5, i] = o[5]
        st[6, i] = o[6]
        st[7, i] = o[7]
        st[8, i] = o[8]
        st[9, i] = o[11]
        st[10, i] = o[12]
        st[12, i] = o[13]
        st[11, i] = uff[i] if has_ff else 0.0
        z[i] = o[9]
        dhat[i] = o[10]
        sliding[i] = o[15]
        fresh[i] = o[14] != 0.0
    return ok
