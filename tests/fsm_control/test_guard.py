"""The input guard: whatever arrives, every mode commands finite volts within the limit.

An element whose measurement or reference is NaN, infinite or beyond MEASUREMENT_LIMIT (or whose
velocity-sensor value is non-finite or beyond VELOCITY_LIMIT) is rejected: it holds its last
output, its state is left untouched, and it is counted in `law.stats`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_control import ControlError, LoopConfig, VelocityConfig, create, modes
from fsm_control.base import MEASUREMENT_LIMIT, VELOCITY_LIMIT

LOOP = LoopConfig()
MEASURED_V = dataclasses.replace(LOOP, velocity=VelocityConfig(source='measured'))
LIM = LOOP.command_limit

value = st.one_of(
    st.floats(-2e-3, 2e-3),  # ordinary
    st.floats(-1.0, 1.0),  # large but accepted: drives everything into saturation
    st.floats(allow_nan=True, allow_infinity=True),  # includes NaN, +-inf, +-1.8e308
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1.0, -1.0, 1.0 + 1e-15]),
)
velocity = st.one_of(
    st.floats(-10.0, 10.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([VELOCITY_LIMIT, -VELOCITY_LIMIT, 1e5, math.nan, 1e308]),
)
sample = st.tuples(st.tuples(value, value), st.tuples(value, value), st.tuples(velocity, velocity))


def bad_elements(y: np.ndarray, r: np.ndarray, v: np.ndarray | None) -> np.ndarray:
    with np.errstate(invalid='ignore'):
        bad = ~(np.abs(y) <= MEASUREMENT_LIMIT) | ~(np.abs(r) <= MEASUREMENT_LIMIT)
        if v is not None:
            bad |= ~(np.abs(v) <= VELOCITY_LIMIT)
    return bad


@settings(max_examples=60, deadline=None)
@given(
    mode=st.sampled_from(modes()),
    measured_velocity=st.booleans(),
    seq=st.lists(sample, min_size=1, max_size=40),
)
def test_any_input_gives_a_finite_command_within_the_limit(mode, measured_velocity, seq) -> None:
    law = create(mode, loop=MEASURED_V if measured_velocity else LOOP)
    previous = np.zeros(2)
    rejected = 0
    # No overflow, division by zero or invalid operation anywhere on the way (underflow of
    # subnormal inputs is harmless).
    with np.errstate(over='raise', divide='raise', invalid='raise'):
        for y, r, v in seq:
            y, r, v = np.array(y), np.array(r), np.array(v)
            vel = v if measured_velocity else None
            u = law.step(y, r, vel)
            assert u.shape == (2,)
            assert np.all(np.isfinite(u))
            assert np.all(np.abs(u) <= LIM)
            bad = bad_elements(y, r, vel)
            np.testing.assert_array_equal(u[bad], previous[bad])  # held
            np.testing.assert_array_equal(u, law.command)
            rejected += int(bad.sum())
            previous = u
    assert law.stats.steps == len(seq)
    assert law.stats.rejected_inputs == rejected
    assert law.stats.held_outputs == rejected


@pytest.mark.parametrize('mode', ['pid', 'dob', 'arc'])
def test_rejected_elements_keep_their_state(mode) -> None:
    """A rejected sample is, for its element, a sample that did not happen."""
    law = create(mode, loop=LOOP, shape=(3,))
    twins = [create(mode, loop=LOOP, shape=(1,)) for _ in range(3)]  # one per element
    rng = np.random.default_rng(0)
    n_rejected = 0
    for k in range(300):
        y = 1e-5 * rng.standard_normal(3)
        sent = y.copy()
        if k % 7 == 3:
            sent[1] = (np.nan, 5.0, -np.inf)[k % 3]
            n_rejected += 1
        held = law.command.copy()
        u = law.step(sent)
        for i, twin in enumerate(twins):
            if np.isfinite(sent[i]) and abs(sent[i]) <= 1.0:
                assert u[i] == twin.step(y[i : i + 1])[0]
            else:
                assert u[i] == held[i]
    assert law.stats.rejected_inputs == n_rejected


def test_a_rejected_first_sample_does_not_kick_that_axis_later() -> None:
    # Start-up is per element: an axis whose first sample is invalid starts at its first valid
    # one (no velocity or derivative kick from 0 to y), as a law created there would.
    for mode in ('pid', 'dob', 'arc'):
        law = create(mode, loop=LOOP)
        assert law.step([np.nan, 2e-4])[0] == 0.0
        u = law.step([3e-4, 2e-4])
        fresh = create(mode, loop=LOOP).step([3e-4, 2e-4])
        assert u[0] == pytest.approx(fresh[0], rel=1e-12), mode


def test_measured_velocity_beyond_the_limit_is_rejected() -> None:
    for mode in ('pid', 'dob', 'arc'):
        law = create(mode, loop=MEASURED_V)
        twin = create(mode, loop=MEASURED_V)
        for _ in range(10):
            law.step([1e-5, 1e-5], velocity=[0.1, 0.1])
            twin.step([1e-5, 1e-5], velocity=[0.1, 0.1])
        held = law.command.copy()
        with np.errstate(over='raise', divide='raise', invalid='raise'):
            u = law.step([1e-5, 1e-5], velocity=[1.7e308, 0.1])
        assert u[0] == held[0]
        assert law.stats.rejected_inputs == 1
        assert law.stats.held_outputs == 1  # not the whole law: no reset
        # The next valid sample continues as if the glitch had not happened.
        np.testing.assert_array_equal(
            law.step([1e-5, 1e-5], velocity=[0.1, 0.1])[0],
            twin.step([1e-5, 1e-5], velocity=[0.1, 0.1])[0],
        )


def test_reference_none_is_zero() -> None:
    a, b = create('arc', loop=LOOP), create('arc', loop=LOOP)
    for k in range(20):
        y = [1e-5 * k, -2e-5]
        np.testing.assert_array_equal(a.step(y), b.step(y, [0.0, 0.0]))


def test_returned_array_is_a_copy() -> None:
    law = create('pid', loop=LOOP)
    u = law.step([1e-4, 0.0])
    u[...] = 123.0
    assert np.all(law.command != 123.0)
    assert np.all(law.step([1e-4, 0.0]) != 123.0)


def test_shape_errors() -> None:
    law = create('pid', loop=LOOP)
    with pytest.raises(ControlError, match=r'expected arrays of shape \(2,\)'):
        law.step([0.0, 0.0, 0.0])
    with pytest.raises(ControlError, match='shape'):
        law.step([0.0, 0.0], [0.0])
    law = create('pid', loop=MEASURED_V)
    with pytest.raises(ControlError, match=r"velocity\.source is 'measured'"):
        law.step([0.0, 0.0])
    with pytest.raises(ControlError, match='velocity of shape'):
        law.step([0.0, 0.0], velocity=[0.0])
