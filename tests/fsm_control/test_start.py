"""A law started on a mirror that sits away from zero gives the PID's command, no add-on kick."""

from __future__ import annotations

import numpy as np
import pytest

from fsm_control import ControllerConfig, ModeSwitcher


@pytest.mark.parametrize('mode', ['dob', 'arc'])
@pytest.mark.parametrize('offset', [1e-3, -2e-4])
def test_first_samples_match_pid_at_an_offset(mode: str, offset: float) -> None:
    y = np.full(2, offset)
    pid = ModeSwitcher(config=ControllerConfig(mode='pid'))
    law = ModeSwitcher(config=ControllerConfig(mode=mode))
    u_pid = pid.step(y)
    u_law = law.step(y)
    # the add-on's own contribution at the first sample is tiny compared with the PID term
    assert np.all(np.abs(u_law - u_pid) <= 0.2 * np.abs(u_pid))
    # and without the start-at-rest rule it would be about 3x (ARC) to 15x (DOB) the PID term
    assert np.all(np.abs(law.law.disturbance_estimate) <= 0.2 * np.abs(u_pid))


def test_a_rejected_first_sample_starts_the_add_on_later() -> None:
    law = ModeSwitcher(config=ControllerConfig(mode='dob'))
    law.step(np.array([np.nan, 1e-3]))
    u = law.step(np.array([1e-3, 1e-3]))
    pid = ModeSwitcher(config=ControllerConfig(mode='pid'))
    u_pid = pid.step(np.array([1e-3, 1e-3]))
    assert abs(u[0] - u_pid[0]) <= 0.2 * abs(u_pid[0])
