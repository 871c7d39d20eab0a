"""PID + ARC (paper section 4): adaptation to a constant disturbance, and the projection.

Paper, end of section 4: "if the external disturbance d is a fixed value, then the value of
dhat could infinitely approach the value of d and finally eliminate the estimation error ...
regardless of the value of K", and eq. (17): the projection (16) keeps dhat in [d_m, d_M].
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_control import ControllerConfig, LoopAnalysis, LoopConfig, ModeSwitcher, create
from fsm_control.laws.arc import ArcConfig, arc_model
from fsm_control.loop_analysis import nominal_plant

LOOP = LoopConfig()
JN = arc_model(LOOP, ArcConfig())[0]
LIM = LOOP.command_limit


@pytest.mark.parametrize('k', [0.1, 0.3, 0.7445, 1.0])
@pytest.mark.parametrize(
    ('d_min', 'd_max', 'd'),
    [
        (-10.0, 10.0, [2.5, -4.0, 0.0, 9.0]),  # the default bounds
        (1.0, 5.0, [2.5, 1.2, 4.9, 3.0]),  # bounds that do not contain 0
        (-6.0, -0.5, [-3.0, -0.6, -5.9, -1.0]),
    ],
)
def test_constant_disturbance_is_learnt_and_error_vanishes(
    k, d_min, d_max, d, mirror_cls, sim
) -> None:
    # Gamma by the design rule, K^2 / (4 Jn) (critically damped error dynamics).
    config = ArcConfig(k=k, gamma=k * k / (4 * JN), d_min=d_min, d_max=d_max)
    law = create('arc', loop=LOOP, config=config, shape=(len(d),))
    assert LoopAnalysis.of(law, nominal_plant(LOOP.model, LOOP.dt)).stable
    n = 8000
    dist = np.broadcast_to(np.array(d), (n, len(d)))
    estimates = []
    run = sim(
        law.step,
        mirror_cls(LOOP.model, LOOP.dt, (len(d),)),
        n,
        d=dist,
        before_step=lambda _k: estimates.append(law.disturbance_estimate.copy()),
    )
    dhat = np.array(estimates)
    assert np.all((dhat >= d_min) & (dhat <= d_max))
    np.testing.assert_allclose(law.disturbance_estimate, d, atol=1e-6)
    assert np.abs(run.y[-200:]).max() < 1e-9  # rad; the disturbance alone moves ~mrad
    assert np.abs(run.y).max() > 1e-6
    # All of it is carried by dhat: the PID integrator and p go to zero (eq. 15 with d = dhat).
    np.testing.assert_allclose(law.handover().integ, 0.0, atol=1e-6)
    np.testing.assert_allclose(law.sliding_variable, 0.0, atol=1e-6)
    np.testing.assert_allclose(run.u[-1], -np.array(d), atol=1e-6)


def test_disturbance_beyond_the_bound_pins_dhat_at_the_bound(mirror_cls, sim) -> None:
    law = create('arc', loop=LOOP, config=ArcConfig(d_min=-2.0, d_max=2.0), shape=(2,))
    n = 4000
    dist = np.broadcast_to([3.0, -3.5], (n, 2))
    run = sim(law.step, mirror_cls(LOOP.model, LOOP.dt), n, d=dist)
    np.testing.assert_array_equal(law.disturbance_estimate, [2.0, -2.0])
    # The robust term takes the rest: Jn p' + K p = d - dhat gives p = (d - dhat) / K, and
    # the command still cancels d, so the error vanishes.
    k = ArcConfig().k
    np.testing.assert_allclose(law.sliding_variable, [1.0 / k, -1.5 / k], rtol=1e-6)
    np.testing.assert_allclose(run.u[-1], [-3.0, 3.5], rtol=1e-9)
    assert np.abs(run.y[-100:]).max() < 1e-9


# -- eq. (17): dhat never leaves [d_m, d_M] --------------------------------------------------

bounds = (
    st.tuples(
        st.floats(-LIM + 0.01, LIM - 0.01, allow_nan=False),
        st.floats(-LIM + 0.01, LIM - 0.01, allow_nan=False),
    )
    .filter(lambda b: abs(b[0] - b[1]) > 1e-6)
    .map(sorted)
)
sample = st.one_of(
    st.floats(-1e-3, 1e-3),  # ordinary measurements
    st.floats(-1.0, 1.0),  # large but accepted
    st.floats(allow_nan=True, allow_infinity=True),  # anything: NaN, +-inf, +-1e308
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1.0000001, 1e-300]),
)
sequence = st.lists(st.tuples(sample, sample, sample), min_size=1, max_size=60)


@settings(max_examples=150, deadline=None)
@given(
    b=bounds,
    seq=sequence,
    measured_velocity=st.booleans(),
    k=st.floats(0.01, 5.0),
    gamma=st.floats(1.0, 1e5),
)
def test_dhat_stays_within_the_bounds(b, seq, measured_velocity, k, gamma) -> None:
    d_min, d_max = b
    loop = dataclasses.replace(
        LOOP,
        velocity=dataclasses.replace(
            LOOP.velocity, source='measured' if measured_velocity else 'difference'
        ),
    )
    config = ArcConfig(k=k, gamma=gamma, d_min=d_min, d_max=d_max)
    law = create('arc', loop=loop, config=config, shape=(2,))
    assert np.all((law.disturbance_estimate >= d_min) & (law.disturbance_estimate <= d_max))
    for y0, y1, v in seq:
        kwargs = {'velocity': [v, -v]} if measured_velocity else {}
        u = law.step([y0, y1], [0.0, 1e-4], **kwargs)
        dhat = law.disturbance_estimate
        assert np.all((dhat >= d_min) & (dhat <= d_max)), (dhat, d_min, d_max)
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= LIM)


def test_handover_into_arc_clips_the_estimate_to_the_bounds() -> None:
    config = ControllerConfig(mode='pid').with_updates({'arc.d_min': 0.5, 'arc.d_max': 1.5})
    ctl = ModeSwitcher(config=config)
    for _ in range(20):
        ctl.step([-0.05, 0.05])  # the PID saturates and its integrator winds both ways
    h = ctl.law.handover()
    ctl.switch('arc')
    # ARC starts at its equilibrium estimate, dhat = Cn y - integ - c, projected (eq. 16).
    cn = arc_model(LOOP, config.section('arc'))[2]
    target = cn * h.y_prev - h.integ - h.c
    assert target[0] < 0.5 < 1.5 < target[1]
    np.testing.assert_array_equal(ctl.law.disturbance_estimate, [0.5, 1.5])


# -- saturation: z and dhat do not wind up ----------------------------------------------------


def _saturating_run(antiwindup: str, mirror_cls, sim):
    """0.1 rad (beyond the +-10 V reach of ~59 mrad) for 0.4 s, then 5 mrad."""
    loop = dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, antiwindup=antiwindup))
    law = create('arc', loop=loop, shape=(1,))
    n = 6000
    r = np.zeros((n, 1))
    r[500:2500], r[2500:] = 0.1, 0.005
    p, dhat = [], []

    def probe(_k: int) -> None:
        p.append(float(law.sliding_variable[0]))
        dhat.append(float(law.disturbance_estimate[0]))

    run = sim(law.step, mirror_cls(loop.model, loop.dt, (1,)), n, r=r, before_step=probe)
    err = np.abs(r[2500:, 0] - run.theta[2500:, 0])
    late = np.nonzero(err > 0.02 * 0.005)[0]  # 2 % band of the final reference
    return law, np.array(p), np.array(dhat), (late[-1] + 1) * loop.dt, run


def test_saturation_winds_up_the_law_as_written(mirror_cls, sim) -> None:
    # The paper's law verbatim: the cut command makes p run away and dhat learn the
    # shortfall as a disturbance, up to its bound.
    law, p, dhat, *_ = _saturating_run('none', mirror_cls, sim)
    assert law.stats.saturated_samples > 1000
    assert np.abs(p[1000:2500]).max() > 100.0
    assert np.abs(dhat).max() == pytest.approx(10.0)


@pytest.mark.parametrize('antiwindup', ['back_calculation', 'conditional_integration'])
def test_with_antiwindup_p_and_dhat_stay_put_under_saturation(antiwindup, mirror_cls, sim):
    law, p, dhat, settle, run = _saturating_run(antiwindup, mirror_cls, sim)
    assert law.stats.saturated_samples > 1000
    assert np.abs(run.u).max() == LIM
    # Jn p' = d - dhat - K p with d = 0: p and dhat stay near zero all through.
    assert np.abs(p[1000:2500]).max() < 1.0
    assert np.abs(dhat).max() < 1.0
    *_, settle_none, _ = _saturating_run('none', mirror_cls, sim)
    assert settle < 0.8 * settle_none  # the recovery after the saturation is faster
    assert abs(run.theta[-1, 0] - 0.005) < 1e-9


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-1e-3, 1e-3), min_size=50, max_size=400),
    st.sampled_from(['back_calculation', 'conditional_integration']),
)
def test_within_the_limit_antiwindup_changes_nothing(refs, antiwindup) -> None:
    # No sample saturates (|r| <= 1 mrad: a few volts at most), so every strategy runs the
    # paper's law bit for bit.
    laws = [
        create(
            'arc',
            loop=dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, antiwindup=aw)),
            shape=(1,),
        )
        for aw in ('none', antiwindup)
    ]
    y = np.zeros(1)
    for r in refs:
        u0 = laws[0].step(y, np.array([r]))
        u1 = laws[1].step(y, np.array([r]))
        assert laws[0].stats.saturated_samples == 0
        np.testing.assert_array_equal(u0, u1)
        y = 0.5 * y + 1e-4 * u0  # any causal response: both laws see the same measurement
