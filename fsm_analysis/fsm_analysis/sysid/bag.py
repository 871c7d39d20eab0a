"""Sweep records from bags, and bags from simulated sweeps (no rclpy).

Reading (`read_sweep_bag`): `<ns>/measured` (y, rad) and `<ns>/command` (u, V) are paired by
header stamp (the command carries the stamp of the measurement it answers; repeated stamps,
re-sent in lock-step, count once). `<ns>/controller/state`, when recorded, gives the mode of
every sample and, in mode `excite`, the excitation r (its effort entries): the record is cut to
the longest uninterrupted stretch of mode excite, and is closed loop when u differs from r by
more than a constant operating point. Without the state topic the whole record is used and the
command is taken as the excitation (open loop), with a note saying so.

Writing (`write_sweep_bag`): the same three topics from an engine trace, as the graph records
them (CDR little-endian, stamps = sample times from 0), so `fsm-sysid --simulate --record DIR`
produces a bag that `fsm-sysid DIR` reads.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.engine import Trace
from fsm_analysis.errors import SysIdError
from fsm_analysis.sysid.data import SweepRecord
from fsm_bag import (
    BagReader,
    BagWriter,
    BagWriterOptions,
    contract_qos,
    open_bag,
    read_controller_state,
    read_vector3,
)
from fsm_control.blocks import lowpass_pole
from fsm_control.laws.excitation import ExcitationLaw
from fsm_control.registry import mode_for_id
from fsm_msgs_py.cdr import encode_controller_state, encode_vector3_stamped
from fsm_msgs_py.topics import COMMAND, CONTROLLER_STATE, MEASURED, resolve
from fsm_msgs_py.units import ACTUATOR_FRAME, AXES, MIRROR_FRAME

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000
#: Relative tolerance of "u - r is constant" (open loop: u = u0 + r up to rounding).
_OPEN_LOOP_TOL = 1e-9


# -- reading ----------------------------------------------------------------------------------------


def _require(bag: BagReader, topic: str, role: str) -> None:
    info = bag.topics.get(topic)
    have = ', '.join(sorted(bag.topics)) or 'none'
    if info is None:
        msg = f'bag {bag.path} has no topic {topic} ({role}); topics in the bag: {have}'
        raise SysIdError(msg)
    if info.count == 0:
        msg = f'bag {bag.path}: topic {topic} ({role}) has no messages'
        raise SysIdError(msg)


def _unique(stamps: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.intp]]:
    order = np.argsort(stamps, kind='stable')
    s = stamps[order]
    first = np.ones(len(s), dtype=bool)
    first[1:] = s[1:] != s[:-1]
    return s[first], order[first]


def read_sweep_bag(path: str | Path, *, namespace: str = 'fsm') -> SweepRecord:
    """The identification record in a bag (see the module docstring)."""
    ns = '/' + namespace.strip('/')
    t_meas = resolve(MEASURED.name, ns)
    t_cmd = resolve(COMMAND.name, ns)
    t_state = resolve(CONTROLLER_STATE.name, ns)
    notes: list[str] = []
    with open_bag(path) as bag:
        _require(bag, t_meas, 'measured angle y')
        _require(bag, t_cmd, 'applied command u')
        meas = read_vector3(bag, t_meas)
        cmd = read_vector3(bag, t_cmd)
        state = None
        if t_state in bag.topics and bag.topics[t_state].count > 0:
            state = read_controller_state(bag, t_state)
        source = f'bag {bag.path}'
    ms, mi = _unique(meas.stamp_ns)
    cs, ci = _unique(cmd.stamp_ns)
    common, im, ic = np.intersect1d(ms, cs, assume_unique=True, return_indices=True)
    if len(common) < 2:
        msg = (
            f'{source}: no command answers a measurement (no shared header stamps among '
            f'{len(ms)} measurements and {len(cs)} commands)'
        )
        raise SysIdError(msg)
    y_all = meas.vector[mi[im], :2]
    u_all = cmd.vector[ci[ic], :2]
    steps = np.diff(common)
    dt_ns = int(np.median(steps))
    if dt_ns <= 0:
        msg = f'{source}: header stamps do not advance'
        raise SysIdError(msg)
    # Contiguous: consecutive samples one period apart (a lost sample breaks the run).
    link = np.abs(steps - dt_ns) <= dt_ns // 4
    usable = np.ones(len(common), dtype=bool)
    r_all: FloatArray | None = None
    excite_state = False
    if state is not None and len(state):
        ss, si = _unique(state.stamp_ns)
        pos = np.searchsorted(ss, common)
        pos = np.minimum(pos, len(ss) - 1)
        have = ss[pos] == common
        modes = np.asarray(state.mode)[si][pos]
        is_excite = have & (modes == ExcitationLaw.mode)
        if not is_excite.any():
            ran = sorted({str(m) for m in np.unique(modes[have])}) or ['(none)']
            msg = (
                f'no excitation: the controller ran mode {", ".join(ran)} for the whole record, '
                'never excite; in a closed loop without excitation the response from u to y is '
                'the inverse of the controller, not the mirror (run fsm-launch --mode excite '
                'or fsm-ctl mode excite)'
            )
            raise SysIdError(msg)
        usable = is_excite
        excite_state = True
        r_all = state.disturbance[si][pos]
        coverage = float(np.count_nonzero(have)) / len(common)
        if coverage < 0.999:
            notes.append(f'controller/state covers {100 * coverage:.1f} % of the samples')
    else:
        notes.append(
            'no controller/state topic: the command is taken as the excitation (open loop)'
        )
    # Longest stretch that is usable and uninterrupted.
    start, stop = _best_stretch(usable, link)
    if stop - start < 2:
        msg = f'{source}: no uninterrupted stretch of excitation samples'
        raise SysIdError(msg)
    if start > 0 or stop < len(common):
        notes.append(
            f'used samples {start}..{stop - 1} of {len(common)} '
            f'({(stop - start) * dt_ns / _NS:.3g} s of mode excite without gaps)'
        )
    u = u_all[start:stop]
    y = y_all[start:stop]
    closed = False
    r: FloatArray | None = None
    if excite_state and r_all is not None:
        r = r_all[start:stop]
        d = u - r
        spread = np.abs(d - np.median(d, axis=0))
        tol = _OPEN_LOOP_TOL * (1.0 + np.abs(u))
        closed = float(np.mean(spread > tol)) > 0.5
        notes.append('closed loop (u differs from r)' if closed else 'open loop (u = u0 + r)')
    return SweepRecord(
        dt=dt_ns / _NS,
        command=u,
        measured=y,
        excitation=r,
        closed_loop=closed,
        axes=AXES,
        source=source,
        notes=tuple(notes),
    )


def _best_stretch(mask: NDArray[np.bool_], link: NDArray[np.bool_]) -> tuple[int, int]:
    """Longest [start, stop) with `mask` True throughout and every neighbour pair linked."""
    n = len(mask)
    if not mask.any():
        return 0, 0
    begins = mask.copy()
    begins[1:] &= ~mask[:-1] | ~link
    label = np.cumsum(begins) * mask  # run number of each usable sample, 0 elsewhere
    counts = np.bincount(label, minlength=2)
    counts[0] = 0
    best = int(np.argmax(counts))
    idx = np.flatnonzero(label == best)
    return int(idx[0]), min(int(idx[-1]) + 1, n)


# -- writing ----------------------------------------------------------------------------------------


def velocity_estimate(measured: FloatArray, dt: float, cutoff_hz: float) -> FloatArray:
    """The laws' velocity estimate (backward difference through a first-order low-pass)."""
    from scipy import signal

    a = lowpass_pole(cutoff_hz, dt)
    b = (1.0 - a) / dt
    diff = np.zeros_like(measured)
    diff[1:] = measured[1:] - measured[:-1]
    out: FloatArray = signal.lfilter([b], [1.0, -a], diff, axis=0)
    return out


def write_sweep_bag(
    trace: Trace,
    path: str | Path,
    *,
    namespace: str = 'fsm',
    lane: int = 0,
    velocity_cutoff_hz: float = 1000.0,
) -> Path:
    """Write measured, command and controller/state of one lane of `trace` as a bag."""
    ns = '/' + namespace.strip('/')
    dt_ns = round(trace.dt * _NS)
    if not math.isclose(dt_ns / _NS, trace.dt, rel_tol=1e-9):
        msg = f'sample time {trace.dt} s is not a whole number of nanoseconds'
        raise SysIdError(msg)
    n = trace.n_samples
    stamps = np.arange(n, dtype=np.int64) * dt_ns
    y = trace.measured[:, lane, :2]
    u = trace.command[:, lane, :2]
    zeros = np.zeros((n, 1))
    msgs_y = encode_vector3_stamped(stamps, np.hstack([y, zeros]), MIRROR_FRAME)
    msgs_u = encode_vector3_stamped(stamps, np.hstack([u, zeros]), ACTUATOR_FRAME)
    v = velocity_estimate(y, trace.dt, velocity_cutoff_hz)
    e = trace.error[:, lane, :2]
    d = trace.estimate[:, lane, :2]
    ids = trace.mode_ids
    names = {int(mid): mode_for_id(int(mid)) for mid in np.unique(ids)}
    msgs_s = encode_controller_state(stamps, [names[int(i)] for i in ids], ids, e, v, d)
    out = Path(path)
    options = BagWriterOptions(flush_interval_s=None, fsync=False, flush_thread=False)
    t_meas = resolve(MEASURED.name, ns)
    t_cmd = resolve(COMMAND.name, ns)
    t_state = resolve(CONTROLLER_STATE.name, ns)
    with BagWriter(out, options=options) as bag:
        bag.add_topic(t_meas, MEASURED.type, qos=contract_qos(MEASURED.qos))
        bag.add_topic(t_cmd, COMMAND.type, qos=contract_qos(COMMAND.qos))
        bag.add_topic(t_state, CONTROLLER_STATE.type, qos=contract_qos(CONTROLLER_STATE.qos))
        for k in range(n):
            t = int(stamps[k])
            bag.write(t_meas, t, msgs_y[k])
            bag.write(t_cmd, t, msgs_u[k])
            bag.write(t_state, t, msgs_s[k])
    return out


__all__ = [
    'read_sweep_bag',
    'velocity_estimate',
    'write_sweep_bag',
]
