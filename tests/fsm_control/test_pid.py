"""PID with differential feedback: the closed loop against an independent python-control model,
start-up, anti-windup and clamps.

The independent side is built only from the discretization documented in `fsm_control.base`:

    integral    I = i dt / (1 - z^-1) e                         (backward Euler)
    derivative  D = d (1 - a_d)/dt (1 - z^-1)/(1 - a_d z^-1) e,  a_d = exp(-2 pi f_d dt)
                or D = -d V y (derivative on the velocity estimate)
    velocity    V = (1 - a_v)/dt (1 - z^-1)/(1 - a_v z^-1),       a_v = exp(-2 pi f_v dt)
    law         u = p e + I + D - alpha V y,  e = r - y
    plant       y = z^-1 Gd(z) (z^-1 u + d),  Gd = c2d(k_rad / (s^2 + b1 s + b0), dt, 'zoh')
"""

from __future__ import annotations

import dataclasses
import math

import control as ct
import numpy as np
import pytest

from fsm_control import LoopConfig, create, nominal_plant

N = 3000
K_STEP = 10  # the reference steps here (the law starts at rest, like the LTI model)
K_DIST = 1500  # the input disturbance steps here
R_STEP = 1e-4  # rad
D_STEP = 0.2  # V


def independent_closed_loop(loop: LoopConfig) -> ct.InterconnectedSystem:
    """Closed loop r, d -> y, u built with python-control from the documented equations."""
    dt, pid, m = loop.dt, loop.pid, loop.model
    z = ct.tf([1.0, 0.0], [1.0], dt)
    one = ct.tf([1.0], [1.0], dt)
    a_d = math.exp(-2 * math.pi * pid.d_cutoff_hz * dt)
    a_v = math.exp(-2 * math.pi * loop.velocity.cutoff_hz * dt)
    integral = pid.i * dt * z / (z - 1)
    velocity = (1 - a_v) / dt * (z - 1) / (z - a_v)
    if pid.d_source == 'error':
        c_e = pid.p * one + integral + pid.d * (1 - a_d) / dt * (z - 1) / (z - a_d)
        c_y = loop.feedback.alpha * velocity
    else:
        c_e = pid.p * one + integral
        c_y = (pid.d + loop.feedback.alpha) * velocity
    k_rad = m.num[0] * m.unit_rad  # 455000 * 1e-3
    gd = ct.c2d(ct.tf([k_rad], list(m.den)), dt, 'zoh')
    blocks = [
        ct.ss(c_e, inputs='e', outputs='ue', name='c_e'),
        ct.ss(c_y, inputs='y', outputs='uy', name='c_y'),
        ct.ss(1 / z, inputs='u', outputs='ud', name='cmd_delay'),
        ct.ss(gd, inputs='w', outputs='th', name='mirror'),
        ct.ss(1 / z, inputs='th', outputs='y', name='meas_delay'),
        ct.summing_junction(['r', '-y'], 'e', dt=dt, name='err'),
        ct.summing_junction(['ue', '-uy'], 'u', dt=dt, name='law'),
        ct.summing_junction(['ud', 'd'], 'w', dt=dt, name='input'),
    ]
    return ct.interconnect(blocks, inplist=['r', 'd'], outlist=['y', 'u'])


def inputs() -> tuple[np.ndarray, np.ndarray]:
    r = np.zeros(N)
    r[K_STEP:] = R_STEP
    d = np.zeros(N)
    d[K_DIST:] = D_STEP
    return r, d


@pytest.mark.parametrize('d_source', ['error', 'velocity'])
def test_closed_loop_matches_python_control(d_source, mirror_cls, sim) -> None:
    base = LoopConfig()
    loop = dataclasses.replace(base, pid=dataclasses.replace(base.pid, d_source=d_source))
    r, d = inputs()
    # Independent side: python-control's simulation of the interconnected discrete system.
    closed = independent_closed_loop(loop)
    t = np.arange(N) * loop.dt
    resp = ct.forced_response(closed, t, np.vstack([r, d]))
    y_ref, u_ref = resp.outputs[0], resp.outputs[1]
    # The suite's side: the law's step() in a loop against the exact mirror recursion.
    law = create('pid', loop=loop, shape=(1,))
    run = sim(law.step, mirror_cls(loop.model, loop.dt, (1,)), N, r=r[:, None], d=d[:, None])
    # Small signals: nothing saturates or clamps, so the law is linear throughout.
    assert law.stats.saturated_samples == 0
    assert np.abs(run.u).max() < 0.5 * loop.command_limit
    assert np.abs(law.handover().integ).max() < loop.pid.i_clamp
    assert np.abs(y_ref).max() > 0.5 * R_STEP  # the comparison is not trivially of zeros
    assert np.abs(run.y[:, 0] - y_ref).max() <= 1e-9
    assert np.abs(run.u[:, 0] - u_ref).max() <= 1e-9 * np.abs(u_ref).max()
    # The loop settles: zero error to the reference step and after the disturbance step.
    assert abs(run.y[K_DIST - 1, 0] - R_STEP) < 1e-3 * R_STEP
    assert abs(run.y[-1, 0] - R_STEP) < 1e-3 * R_STEP


def test_first_sample_gives_no_derivative_or_velocity_kick() -> None:
    # The law starts at its first measurement: y_prev = y, e_prev = e (no kick from 0 -> y).
    loop = LoopConfig()
    y0 = np.array([3e-4, -2e-4])
    law = create('pid', loop=loop)
    u = law.step(y0)
    expected = -(loop.pid.p + loop.pid.i * loop.dt) * y0  # p e + i dt e, e = -y0
    np.testing.assert_allclose(u, expected, rtol=1e-12)
    np.testing.assert_array_equal(law.velocity_estimate, 0.0)


# -- anti-windup and clamps ------------------------------------------------------------------


def step_response(
    antiwindup: str, *, r_step: float, command_limit: float = 4.0, n: int = 2500
) -> tuple[float, int, int]:
    """(overshoot, settling sample, saturated samples) of a reference step at sample 10.

    A 4 V limit and a 22 mrad step (3.7 V needed in steady state): the command saturates for
    tens of milliseconds while the integrator (clamp 10 V) could wind up.
    """
    base = LoopConfig(command_limit=command_limit)
    loop = dataclasses.replace(base, pid=dataclasses.replace(base.pid, antiwindup=antiwindup))
    law = create('pid', loop=loop, shape=(1,))
    plant = nominal_plant(loop.model, loop.dt)
    x = np.zeros(plant.n_states)
    ys = np.empty(n)
    saturated = 0
    for k in range(n):
        y = float(plant.C[0] @ x)
        u = law.step([y], [r_step if k >= 10 else 0.0])
        saturated += int(abs(u[0]) >= command_limit)
        ys[k] = y
        x = plant.A @ x + plant.B @ np.array([u[0], 0.0])
    assert saturated == law.stats.saturated_samples
    overshoot = float(ys.max()) / r_step - 1.0
    outside = np.nonzero(np.abs(ys / r_step - 1.0) > 0.02)[0]
    return overshoot, int(outside[-1]) + 1, saturated


def test_antiwindup_recovers_faster_than_none() -> None:
    # The linear loop's own overshoot (MIGO tunes for load disturbances, not for steps).
    linear, _, sat = step_response('none', r_step=1e-5)
    assert sat == 0
    over_none, settle_none, sat_none = step_response('none', r_step=0.022)
    assert sat_none > 200  # long saturation ...
    assert over_none > linear + 0.05  # ... and windup: overshoot beyond the linear loop's
    for strategy in ('back_calculation', 'conditional_integration'):
        over, settle, sat = step_response(strategy, r_step=0.022)
        assert sat < 0.5 * sat_none, strategy
        # Saturation slows the rise and adds overshoot of its own; windup adds more, which the
        # strategies remove: less than 70 % of the excess overshoot of 'none' is left.
        assert over - linear < 0.7 * (over_none - linear), (strategy, over, over_none, linear)
        assert settle < 0.8 * settle_none, (strategy, settle, settle_none)


@pytest.mark.parametrize('antiwindup', ['none', 'back_calculation', 'conditional_integration'])
def test_integrator_and_output_clamps_hold(antiwindup) -> None:
    base = LoopConfig()
    pid = dataclasses.replace(base.pid, antiwindup=antiwindup, i_clamp=0.7, output_clamp=1.5)
    law = create('pid', loop=dataclasses.replace(base, pid=pid))
    rng = np.random.default_rng(3)
    integ_max = mu_max = u_max = 0.0
    for k in range(3000):
        y = 0.05 * np.sin(0.01 * k) + 1e-3 * rng.standard_normal(2)
        u = law.step(y, [0.03, -0.03])
        h = law.handover()
        integ_max = max(integ_max, float(np.abs(h.integ).max()))
        mu_max = max(mu_max, float(np.abs(h.mu).max()))
        u_max = max(u_max, float(np.abs(u).max()))
    assert integ_max == pytest.approx(0.7)  # reached, never exceeded
    assert mu_max == pytest.approx(1.5)
    assert u_max <= base.command_limit
    assert law.stats.saturated_samples > 0


def test_command_limit_holds_and_saturation_is_counted() -> None:
    law = create('pid', loop=LoopConfig())
    for _ in range(50):
        u = law.step([-0.5, 0.5])
        assert np.all(np.abs(u) <= 10.0)
    np.testing.assert_array_equal(np.abs(law.command), 10.0)
    assert law.stats.saturated_samples == 2 * 50  # per element: both axes, every sample
