"""The compiled kernel of `fsm_analysis.compiled` (see there): imported only when a run
takes the compiled path, since importing numba costs half a second."""

from __future__ import annotations

import contextlib
import hashlib
import math
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

# the law's step, inlined (its module also sets numba's threading layer to TBB)
from fsm_control import kernel as _law
from fsm_control.kernel import law_sample

FloatArray = NDArray[np.float64]


@numba.njit(cache=True, parallel=True, nogil=True)
def run_block(
    nb: int,
    mode: int,
    aw: int,
    d_on_v: bool,
    p: FloatArray,
    arc: FloatArray,
    sos1: FloatArray,
    sos2: FloatArray,
    lat: int,
    ls: FloatArray,
    fresh: NDArray[np.bool_],
    f1: FloatArray,
    f2: FloatArray,
    vbuf: FloatArray,
    am: FloatArray,
    bu: FloatArray,
    bdist: FloatArray,
    cm: FloatArray,
    lane_states: NDArray[np.int64],
    x: FloatArray,
    applied: FloatArray,
    ymeas: FloatArray,
    plim: float,
    quant: float,
    noise: FloatArray,
    noisy: bool,
    ref: FloatArray,
    dist: FloatArray,
    has_dist: bool,
    out_meas: FloatArray,
    out_theta: FloatArray,
    out_cmd: FloatArray,
    out_est: FloatArray,
) -> None:
    """`nb` samples of every lane and axis. States lanes last, (..., axes, lanes), updated
    in place; the per-sample inputs and outputs (lanes, axes, nb): each element's samples
    contiguous, since an element runs all its samples before the next element."""
    n_axes = ls.shape[1]
    # the coefficients as tuples: in registers for the whole block (law_sample)
    pt = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12])
    at8 = (arc[0], arc[1], arc[2], arc[3], arc[4], arc[5], arc[6], arc[7])
    for lane in numba.prange(ls.shape[2]):
        # the lane's own state count: the padding of a shorter model stays zero
        ns = lane_states[lane]
        xn = np.empty(ns)
        # the lane's model, contiguous and A transposed: the product's inner loop runs over
        # the rows of one column (vectorized), each row summed in the order of j as before
        at = np.empty((ns, ns))
        for i in range(ns):
            for j in range(ns):
                at[j, i] = am[i, j, lane]
        bul = bu[:ns, lane].copy()
        bdl = bdist[:ns, lane].copy()
        cy = cm[0, :ns, lane].copy()
        ct = cm[1, :ns, lane].copy()
        xl = np.empty(ns)
        for a in range(n_axes):
            # law state: y_prev, r_prev, e_prev, v, integ, dstate, u, u_unsat, sat, z, dhat
            y_prev = ls[0, a, lane]
            r_prev = ls[1, a, lane]
            e_prev = ls[2, a, lane]
            v = ls[3, a, lane]
            integ = ls[4, a, lane]
            ds = ls[5, a, lane]
            u = ls[6, a, lane]
            u_unsat = ls[7, a, lane]
            sat = ls[8, a, lane]
            z = ls[9, a, lane]
            dhat = ls[10, a, lane]
            is_fresh = fresh[a, lane]
            y = ymeas[a, lane]
            appl = applied[a, lane]
            for j in range(ns):
                xl[j] = x[j, a, lane]
            for k in range(nb):
                r = ref[lane, a, k]
                theta = 0.0
                for j in range(ns):
                    theta += ct[j] * xl[j]
                out_meas[lane, a, k] = y
                out_theta[lane, a, k] = theta
                o = law_sample(
                    mode, aw, d_on_v, pt, at8, sos1, sos2, lat, f1, f2, vbuf, a, lane,
                    y_prev, r_prev, e_prev, v, integ, ds, u, u_unsat, sat, z, dhat,
                    is_fresh, y, r, 0.0, False,
                )  # fmt: skip
                # by index, not unpacked (law_sample's note)
                y_prev = o[0]
                r_prev = o[1]
                e_prev = o[2]
                v = o[3]
                integ = o[4]
                ds = o[5]
                u = o[6]
                u_unsat = o[7]
                sat = o[8]
                z = o[9]
                dhat = o[10]
                is_fresh = o[14] != 0.0
                out_cmd[lane, a, k] = u
                out_est[lane, a, k] = dhat if mode != 0 else 0.0
                # the plant: the actuator holds a non-finite command and clips at its limit
                uu = u if math.isfinite(u) else appl
                if abs(uu) > plim:
                    uu = plim if uu > 0.0 else -plim
                appl = uu
                d = dist[lane, a, k] if has_dist else 0.0
                for i in range(ns):
                    xn[i] = 0.0
                for j in range(ns):
                    xj = xl[j]
                    for i in range(ns):
                        xn[i] += at[j, i] * xj
                yc = 0.0
                for i in range(ns):
                    xi = xn[i] + bul[i] * uu + bdl[i] * d
                    xl[i] = xi
                    yc += cy[i] * xi
                y = yc + noise[lane, a, k] if noisy else yc
                if quant > 0.0:
                    y = quant * np.rint(y / quant)
            for j in range(ns):
                x[j, a, lane] = xl[j]
            ls[0, a, lane] = y_prev
            ls[1, a, lane] = r_prev
            ls[2, a, lane] = e_prev
            ls[3, a, lane] = v
            ls[4, a, lane] = integ
            ls[5, a, lane] = ds
            ls[6, a, lane] = u
            ls[7, a, lane] = u_unsat
            ls[8, a, lane] = sat
            ls[9, a, lane] = z
            ls[10, a, lane] = dhat
            fresh[a, lane] = is_fresh
            ymeas[a, lane] = y
            applied[a, lane] = appl


@numba.njit(cache=True, parallel=True, nogil=True)
def lane_stats(
    k0: int,
    start: int,
    ref: FloatArray,
    meas: FloatArray,
    cmd: FloatArray,
    q3_start: int,
    q4_start: int,
    at_limit: float,
    sumsq: FloatArray,
    q3: FloatArray,
    q4: FloatArray,
    finite: NDArray[np.bool_],
    saturated: NDArray[np.bool_],
) -> None:
    """Accumulate samples `start`.. of a (lanes, axes, samples) block that begins at sample
    k0 into `montecarlo.LaneStats`' sums, sample by sample (the same sums in any blocking)."""
    lanes, n_axes, nb = meas.shape
    for lane in numba.prange(lanes):
        fin = finite[lane]
        sat = saturated[lane]
        s3 = q3[lane]
        s4 = q4[lane]
        for a in range(n_axes):
            s = sumsq[lane, a]
            for i in range(start, nb):
                e = ref[lane, a, i] - meas[lane, a, i]
                u = cmd[lane, a, i]
                s += e * e
                if not (math.isfinite(e) and math.isfinite(u)):
                    fin = False
                    continue  # a non-finite error counts 0 in the quarters, as in bounded_lanes
                k = k0 + i
                if k >= q4_start:
                    s4 += e * e
                    if abs(u) >= at_limit:
                        sat = True
                elif k >= q3_start:
                    s3 += e * e
            sumsq[lane, a] = s
        finite[lane] = fin
        saturated[lane] = sat
        q3[lane] = s3
        q4[lane] = s4


def _drop_code_of_another_law(dispatcher: Any, law_file: Path) -> None:
    """Forget `dispatcher`'s cached machine code when it was compiled against another
    `law_file`: numba checks a cache against the function's own file only, and `run_block`
    inlines `law_sample` from `fsm_control/kernel.py`, so after an edit of that file alone (a
    source tree, a symlink install) the engine would run the old law beside a node running
    the new one. The law file's digest is kept beside the cache."""
    cache = dispatcher._cache
    if cache.cache_path is None:  # caching off
        return
    digest = hashlib.sha256(law_file.read_bytes()).hexdigest()
    stamp = Path(cache.cache_path) / f'{Path(__file__).stem}.{dispatcher.__name__}.law'
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass  # no stamp yet: code cached without one is not trusted either
    cache.flush()
    with contextlib.suppress(OSError):  # a read-only cache: numba will not save there either
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)


_drop_code_of_another_law(run_block, Path(_law.__file__))
