"""Bumpless switching between modes and bumpless parameter changes (ModeSwitcher).

Issue 3's criterion: switching at random samples between random modes never changes the
command by more than the largest change seen without switching in the same run. The loop runs
on the exact nominal mirror with sensor noise and an input disturbance, so commands move every
sample.

That criterion is statistical, not exact: with a perfect transfer the sample after a switch is
one more draw of the same noise-driven increments, so it exceeds the largest of the other N
with a probability of about 1/N per switch (measured: about 1 in 250 runs of 3 switches against
~1500 increments, with a reconfiguration that provably changes nothing). The examples are
therefore derandomized: the suite is deterministic, and a real bump (a reset observer, an
integrator that does not absorb the difference) shows as a change several times the normal
largest one (measured before the fix of the DOB hand-over: exceeded in 4-23 % of the runs, by
up to 1.7 times). The deterministic checks below pin the transfer down exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_control import ControllerConfig, LoopConfig, ModeSwitcher

#: The control laws of the paper (other registered modes, e.g. an excitation for system
#: identification, change the command on purpose).
MODES = ('pid', 'dob', 'arc')

LOOP = LoopConfig()
DT = LOOP.dt
N_WARM = 300  # before the first switch (start-up transient)
PARAMS = {  # nominal values of the parameters the property changes by +-20 %
    'pid.p': 104.7,
    'pid.i': 1.186e5,
    'pid.d': 0.3497,
    'dob.q_cutoff_hz': 146.8,
    'arc.k': 0.7445,
    'arc.gamma': 63.06,
}


def run_with_changes(
    mirror_cls,
    *,
    mode: str,
    changes: list[tuple[int, dict[str, object] | None]],
    seed: int,
    sigma: float,
    amp: float,
    f_hz: float,
    tail: int = 200,
) -> tuple[np.ndarray, list[int], ModeSwitcher]:
    """Largest |du| over the axes at every sample, the switch samples, and the switcher."""
    rng = np.random.default_rng(seed)
    ctl = ModeSwitcher(config=ControllerConfig(mode=mode), shape=(2,))
    at = {}
    k = N_WARM
    for gap, update in changes:
        at[k] = update
        k += gap
    n = k + tail
    t = np.arange(n)[:, None] * DT
    d = amp * np.sin(2 * np.pi * f_hz * t + rng.uniform(0, 2 * np.pi, 2))
    d = d + 0.5 * amp * rng.standard_normal((n, 2))  # plus a broadband part
    noise = sigma * rng.standard_normal((n, 2))
    mirror = mirror_cls(LOOP.model, DT)
    du = np.zeros(n)
    u_prev = np.zeros(2)
    for k in range(n):
        if at.get(k) is not None:  # None: a mark without a change (same run length)
            ctl.configure(ctl.config.with_updates(at[k]))
        u = ctl.step(mirror.measured + noise[k])
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= LOOP.command_limit)
        du[k] = np.abs(u - u_prev).max()
        u_prev = u
        mirror.advance(u, d[k])
    return du, sorted(at), ctl


def assert_bumpless(du: np.ndarray, switches: list[int]) -> None:
    normal = np.ones(len(du), dtype=bool)
    normal[:100] = False
    normal[switches] = False
    largest = du[normal].max()
    at_switch = du[switches]
    assert at_switch.max() <= largest, (at_switch / largest, switches)


common = {
    'seed': st.integers(0, 2**32 - 1),
    'sigma': st.floats(1e-6, 3e-6),
    'f_hz': st.floats(5.0, 300.0),
}


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    mode=st.sampled_from(MODES),
    targets=st.lists(
        st.tuples(st.integers(200, 500), st.sampled_from(MODES)), min_size=1, max_size=4
    ),
    amp=st.floats(0.0, 0.2),
    **common,
)
def test_switching_between_random_modes_is_bumpless(
    mirror_cls, mode, targets, amp, seed, sigma, f_hz
) -> None:
    changes = [(gap, {'mode': m}) for gap, m in targets]
    du, switches, ctl = run_with_changes(
        mirror_cls, mode=mode, changes=changes, seed=seed, sigma=sigma, amp=amp, f_hz=f_hz
    )
    assert_bumpless(du, switches)
    assert ctl.switches == sum(
        a != b
        for a, b in zip([mode, *[m for _, m in targets]], [m for _, m in targets], strict=False)
    )


@pytest.mark.parametrize('mode', MODES)
@settings(max_examples=10, deadline=None, derandomize=True)
@given(
    updates=st.lists(
        st.tuples(
            st.integers(200, 500),
            st.dictionaries(
                st.sampled_from(sorted(PARAMS)), st.floats(0.8, 1.2), min_size=1, max_size=3
            ),
        ),
        min_size=1,
        max_size=4,
    ),
    amp=st.floats(0.3, 1.0),  # no regime change here, so large motion too
    **common,
)
def test_parameter_changes_are_bumpless(mirror_cls, mode, updates, amp, seed, sigma, f_hz) -> None:
    changes = [(gap, {k: PARAMS[k] * s for k, s in upd.items()}) for gap, upd in updates]
    du, switches, ctl = run_with_changes(
        mirror_cls, mode=mode, changes=changes, seed=seed, sigma=sigma, amp=amp, f_hz=f_hz
    )
    assert_bumpless(du, switches)
    assert ctl.switches == 0
    assert ctl.mode == mode
    assert ctl.law.stats.steps == len(du)  # the counters follow the law across changes


@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
def test_reconfiguration_that_changes_nothing_is_exact(mirror_cls, mode) -> None:
    """Re-selecting the mode, or changing another law's section: the very same commands."""
    kw = {'seed': 3, 'sigma': 2e-6, 'amp': 1.0, 'f_hz': 60.0}
    reference, _, _ = run_with_changes(mirror_cls, mode=mode, changes=[(150, None)] * 3, **kw)
    others = {'pid': {'dob.q_cutoff_hz': 100.0, 'arc.k': 0.3}, 'dob': {'arc.k': 0.3}}
    others['arc'] = {'dob.q_order': 3}
    changes = [(150, {'mode': mode}), (150, others[mode]), (150, {'mode': mode})]
    du, _, ctl = run_with_changes(mirror_cls, mode=mode, changes=changes, **kw)
    np.testing.assert_array_equal(du, reference)
    assert ctl.switches == 0


@pytest.mark.parametrize('target', ['pid', 'dob', 'arc'])
@pytest.mark.parametrize('source', ['pid', 'dob', 'arc'])
def test_switch_at_steady_state_keeps_the_command(mirror_cls, sim, source, target) -> None:
    """Every law cancels a constant disturbance; after a switch the command stays at -d."""
    d = np.array([1.2, -3.0])
    ctl = ModeSwitcher(config=ControllerConfig(mode=source))
    n, k_switch = 7000, 6000
    run = sim(
        ctl.step,
        mirror_cls(LOOP.model, DT),
        n,
        d=np.broadcast_to(d, (n, 2)),
        before_step=lambda k: ctl.switch(target) if k == k_switch else None,
    )
    np.testing.assert_allclose(
        run.u[k_switch - 10 :], np.broadcast_to(-d, (n - k_switch + 10, 2)), atol=1e-8
    )
    assert np.abs(run.y[k_switch - 10 :]).max() < 1e-10
    assert ctl.mode == target


def test_switcher_bookkeeping() -> None:
    ctl = ModeSwitcher(config=ControllerConfig(mode='pid'))
    assert ctl.mode == 'pid'
    for _ in range(3):
        ctl.step([1e-5, 0.0])
    ctl.switch('arc')
    ctl.switch('arc')  # the same mode: not a switch
    ctl.switch('dob')
    assert ctl.switches == 2
    assert ctl.mode == ctl.config.mode == ctl.law.mode == 'dob'
    ctl.step([1e-5, 0.0], [1e-5, 0.0])
    assert ctl.law.stats.steps == 4
    ctl.reset()
    np.testing.assert_array_equal(ctl.law.command, 0.0)


def test_switch_before_the_first_sample_and_with_lanes() -> None:
    ctl = ModeSwitcher(config=ControllerConfig(mode='arc'), shape=(5, 2))
    ctl.switch('dob')  # nothing recorded yet
    u = ctl.step(np.full((5, 2), 1e-4))
    assert u.shape == (5, 2)
    # The law starts at its first sample: no velocity kick, as if it had been created there.
    fresh = ModeSwitcher(config=ControllerConfig(mode='dob'), shape=(5, 2))
    np.testing.assert_allclose(u, fresh.step(np.full((5, 2), 1e-4)), rtol=1e-12)


@pytest.mark.parametrize('mode', MODES)
@pytest.mark.parametrize('held', [(0.0, 0.0), (1.5, -0.5)], ids=['from-0V', 'from-held'])
def test_start_from_continues_the_held_output(mode, held) -> None:
    """A managed controller's activation: at rest at y, the first command is the held output
    plus one integrator step (PID's i dt e), not a fresh law's jump to kp e."""
    cfg = ControllerConfig(loop=LoopConfig()).with_updates({'mode': mode})
    y, r = np.array([50e-6, -30e-6]), np.zeros(2)
    fresh = ModeSwitcher(config=cfg, shape=(2,)).step(y, r)
    sw = ModeSwitcher(config=cfg, shape=(2,))
    sw.start_from(y, r, np.asarray(held))
    u = sw.step(y, r)
    pid = cfg.loop.pid
    step = pid.i * cfg.loop.dt * (r - y)
    if mode == 'pid':
        np.testing.assert_allclose(u, np.asarray(held) + step, rtol=1e-12, atol=1e-15)
    if held == (0.0, 0.0):
        # far from the fresh law's (p + i dt) e: what a start without hand-over commands
        assert np.all(np.abs(u) < 0.5 * np.abs(fresh))
    else:
        # the add-ons react to the held output within a sample, but nothing jumps to 0
        assert np.all(np.abs(u - np.asarray(held)) < 0.1 * np.abs(np.asarray(held)))


def test_start_from_refuses_non_finite_values() -> None:
    from fsm_control.errors import ControlError

    sw = ModeSwitcher(config=ControllerConfig(loop=LoopConfig()), shape=(2,))
    with pytest.raises(ControlError, match='finite'):
        sw.start_from(np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2))
