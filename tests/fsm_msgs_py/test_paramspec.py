"""Parameter specs: the ranges and choices the nodes enforce."""

from __future__ import annotations

import math

import pytest

from fsm_msgs_py.paramspec import ParamSpec, check_value

SPEC = ParamSpec(name='watchdog_timeout', default=0.2, description='d', min=1e-4, max=60.0)
MODE = ParamSpec(name='time_mode', default='lockstep', description='d', choices=('a', 'b'))


@pytest.mark.parametrize('value', [1e-4, 0.2, 60.0, 1])
def test_inside_the_range_passes(value: float) -> None:
    assert check_value(SPEC, value) is None


@pytest.mark.parametrize(
    ('value', 'reason'),
    [
        (-1.0, 'watchdog_timeout must be >= 0.0001, got -1'),
        (0.0, 'watchdog_timeout must be >= 0.0001, got 0'),
        (61.0, 'watchdog_timeout must be <= 60, got 61'),
        (math.inf, 'watchdog_timeout must be <= 60, got inf'),
        (math.nan, 'watchdog_timeout must be >= 0.0001, got nan'),
    ],
)
def test_outside_the_range_gives_the_reason(value: float, reason: str) -> None:
    assert check_value(SPEC, value) == reason


def test_choices() -> None:
    assert check_value(MODE, 'a') is None
    assert check_value(MODE, 'c') == "time_mode must be one of a, b, got 'c'"


def test_non_numbers_and_bools_skip_the_range() -> None:
    assert check_value(SPEC, 'text') is None
    assert check_value(SPEC, True) is None
