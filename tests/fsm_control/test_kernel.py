"""The compiled step (fsm_control.kernel) against the numpy law, sample by sample.

The node runs the compiled step (`law_engine: compiled`) on the law's own state arrays; the
numpy step is the reference. Both must agree within 1e-12 on every output and every state
(measured: bitwise), whatever the option, the input and the mode switches.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from fsm_control import ControllerConfig
from fsm_control.base import in_place
from fsm_control.errors import ControlError
from fsm_control.switching import ModeSwitcher, load_compiled

TOL = 1e-12


def _states(sw: ModeSwitcher) -> list[np.ndarray]:
    law = sw.law
    return [np.asarray(s, dtype=float).copy() for s in law._all_states()]


def _run_both(
    cfg: ControllerConfig,
    n: int,
    inputs: Callable[[int, np.random.Generator], dict[str, Any]],
    *,
    shape: tuple[int, ...] = (2,),
    events: Callable[[int, ModeSwitcher], None] | None = None,
    compile_at: int = 0,
) -> tuple[float, float, ModeSwitcher, ModeSwitcher]:
    """(max |u difference|, max state difference) of a numpy and a compiled switcher fed the
    same inputs, and the two; the second takes the compiled step from sample `compile_at` on.
    The numpy one's largest |mu| goes to its `peak_mu`."""
    ref = ModeSwitcher(config=cfg, shape=shape)
    cmp_ = ModeSwitcher(config=cfg, shape=shape, compiled=compile_at == 0)
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    du = ds = 0.0
    ref.peak_mu = 0.0  # type: ignore[attr-defined]
    for k in range(n):
        if k == compile_at and compile_at:
            cmp_.use_compiled()
        if events is not None:
            events(k, ref)
            events(k, cmp_)
        ua = ref.step(**inputs(k, rng_a))
        ub = cmp_.step(**inputs(k, rng_b))
        du = max(du, float(np.max(np.abs(ua - ub))))
        ref.peak_mu = max(ref.peak_mu, float(np.max(np.abs(ref.law._mu))))  # type: ignore[attr-defined]
        for a, b in zip(_states(ref), _states(cmp_), strict=True):
            ds = max(ds, float(np.max(np.abs(a - b))))
    return du, ds, ref, cmp_


def _noisy(offset: float = 2e-4, bad_every: int = 0) -> Callable[[int, np.random.Generator], dict]:
    """A wandering measurement that saturates the command now and then; every `bad_every`
    samples one axis is NaN or beyond the measurement limit (rejected, output held)."""

    def make(k: int, rng: np.random.Generator) -> dict[str, Any]:
        y = offset * np.sin(2 * np.pi * k / 700.0) + rng.normal(0.0, 2e-5, 2)
        if bad_every and k % bad_every == 3:
            y[k % 2] = np.nan if k % 3 else 5.0
        return {'measured': y}

    return make


CASES: dict[str, dict[str, object]] = {
    'pid': {'mode': 'pid'},
    'pid-back-calculation': {'mode': 'pid', 'pid.antiwindup': 'back_calculation'},
    # both clamps act (the integrator would ramp to ~10 V, mu to ~6): no saturation then
    'pid-clamps': {'mode': 'pid', 'pid.i_clamp': 6.0, 'pid.output_clamp': 5.0},
    'pid-conditional-d-on-velocity': {
        'mode': 'pid',
        'pid.antiwindup': 'conditional_integration',
        'pid.d_source': 'velocity',
    },
    'dob': {'mode': 'dob'},
    'dob-latency0-butterworth3': {
        'mode': 'dob',
        'dob.latency_samples': 0,
        'dob.q_type': 'butterworth',
        'dob.q_order': 3,
    },
    'arc': {'mode': 'arc'},
    'arc-raw-no-antiwindup': {'mode': 'arc', 'arc.model': 'raw', 'pid.antiwindup': 'none'},
}


@pytest.mark.parametrize('updates', list(CASES.values()), ids=list(CASES))
def test_compiled_step_equals_the_numpy_law(updates: dict[str, object]) -> None:
    cfg = ControllerConfig().with_updates(updates)
    du, ds, ref, cmp_ = _run_both(cfg, 3000, _noisy(2e-3, bad_every=97))
    assert cmp_.law.uses_compiled
    assert not ref.law.uses_compiled
    assert du <= TOL
    assert ds <= TOL
    # the run exercised what it claims: saturation or the clamps, and rejected inputs
    law = ref.law
    if 'pid.output_clamp' in updates:
        assert ref.peak_mu == updates['pid.output_clamp']  # type: ignore[attr-defined]
    else:
        assert law.stats.saturated_samples > 0
    assert law.stats.rejected_inputs > 0
    assert cmp_.law.stats == ref.law.stats


def test_compiled_step_with_a_feedforward_many_lanes_and_a_reference() -> None:
    cfg = ControllerConfig(mode='dob')
    shape = (3, 2)

    def inputs(k: int, rng: np.random.Generator) -> dict[str, Any]:
        return {
            'measured': rng.normal(0.0, 1e-4, shape),
            'reference': np.full(shape, 1e-4 * np.sign(np.sin(k / 50.0))),
        }

    ref = ModeSwitcher(config=cfg, shape=shape)
    cmp_ = ModeSwitcher(config=cfg, shape=shape, compiled=True)
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    worst = 0.0
    for k in range(2000):
        uff = np.full(shape, 0.3 * np.sin(k / 30.0))
        a = ref.law.step(**inputs(k, rng_a), feedforward=uff)
        b = cmp_.law.step(**inputs(k, rng_b), feedforward=uff)
        worst = max(worst, float(np.max(np.abs(a - b))))
    assert worst <= TOL
    for a, b in zip(_states(ref), _states(cmp_), strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=TOL)
    assert np.any(ref.law._uff != 0.0)  # the feedforward's share was kept


def test_mode_switches_and_a_late_swap_to_the_compiled_step_change_no_number() -> None:
    """pid -> dob -> arc -> pid (bumpless hand-overs) with a gain change, and a law that
    starts on numpy and takes the compiled step at sample 700, as the node does."""

    def events(k: int, sw: ModeSwitcher) -> None:
        if k == 500:
            sw.switch('dob')
        elif k == 1200:
            sw.switch('arc')
        elif k == 1800:
            sw.configure(sw.config.with_updates({'arc.k': 0.5, 'pid.p': 80.0}))
        elif k == 2400:
            sw.switch('pid')

    for compile_at in (0, 700):
        du, ds, ref, cmp_ = _run_both(
            ControllerConfig(mode='pid'), 3000, _noisy(), events=events, compile_at=compile_at
        )
        assert du <= TOL
        assert ds <= TOL
        assert cmp_.switches == ref.switches == 3
        assert cmp_.law.uses_compiled


def test_a_measured_velocity_takes_the_numpy_step_and_agrees() -> None:
    cfg = ControllerConfig().with_updates({'mode': 'arc', 'velocity.source': 'measured'})

    def inputs(k: int, rng: np.random.Generator) -> dict[str, Any]:
        return {'measured': rng.normal(0.0, 1e-4, 2), 'velocity': rng.normal(0.0, 0.1, 2)}

    du, ds, _, cmp_ = _run_both(cfg, 500, inputs)
    assert cmp_.law.uses_compiled
    assert du <= TOL
    assert ds <= TOL


def test_a_mode_without_a_compiled_step_says_so_and_runs_numpy() -> None:
    from fsm_control.registry import law_class, modes

    plain = [m for m in modes() if not law_class(m).compiled]
    assert plain  # the excitation law has none
    cfg = ControllerConfig(mode=plain[0])
    sw = ModeSwitcher(config=cfg, shape=(2,), compiled=True)
    assert not sw.law.uses_compiled
    with pytest.raises(ControlError, match='has no compiled step'):
        sw.law.use_compiled()
    sw.switch('pid')  # a later law that has one takes it
    assert sw.law.uses_compiled


def test_in_place_views_never_copy() -> None:
    block = np.zeros((4, 3, 2))
    view = in_place(block, (4, 6))
    view[1, 5] = 7.0
    assert block[1, 2, 1] == 7.0
    with pytest.raises(AttributeError):
        in_place(block[:, ::2], (4, 4))  # a strided slice cannot be reshaped without a copy


def test_load_compiled_returns_and_leaves_a_working_step() -> None:
    assert load_compiled() >= 0.0
    sw = ModeSwitcher(config=ControllerConfig(mode='arc'), shape=(2,), compiled=True)
    u = sw.step(np.array([1e-4, -1e-4]))
    assert np.all(np.isfinite(u))


def test_one_machine_code_whatever_arrays_the_caller_passes() -> None:
    """numba compiles one machine code per argument type (a read-only or strided array is
    another type): the law copies its inputs into arrays of its own, so a caller's arrays
    never start a 10-20 s compile mid-run (the node's first samples in a fresh install)."""
    from fsm_control import kernel

    frozen = np.array([1e-4, -2e-4])
    frozen.flags.writeable = False
    strided = np.zeros((2, 2))[:, 0]
    for shape in ((2,), (3, 2)):
        for mode in ('pid', 'dob', 'arc'):
            sw = ModeSwitcher(config=ControllerConfig(mode=mode), shape=shape, compiled=True)
            many = shape != (2,)
            sw.step(np.full(shape, 1e-4))  # reference None: the law's read-only zeros
            sw.step(np.full(shape, 1e-4) if many else frozen, reference=np.zeros(shape))
            if not many:
                sw.step(strided, reference=frozen)
                sw.step([1, 0], reference=[0, 0])  # integers, a list
            assert sw.law.uses_compiled
    assert len(kernel.step_elements.signatures) == 1
