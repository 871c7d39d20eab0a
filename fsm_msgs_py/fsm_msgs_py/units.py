"""Units, axes and frame ids. Topics carry SI units (REP 103); reports show urad."""

from __future__ import annotations

from typing import Final

AXES: Final = ('tip', 'tilt')
N_AXES: Final = len(AXES)

#: Standard gravity, for profiles given in g.
G0: Final = 9.80665

RAD: Final = 1.0
MRAD: Final = 1e-3
URAD: Final = 1e-6

#: Frame of the mirror angles (measured, reference, controller state).
MIRROR_FRAME: Final = 'fsm_mirror'
#: Frame of the base acceleration at the mirror mount.
BASE_FRAME: Final = 'fsm_base'
#: Frame id of the voltage command (the actuator driver).
ACTUATOR_FRAME: Final = 'fsm_actuator'

NS_PER_S: Final = 1_000_000_000


def to_urad(value_rad: float) -> float:
    """Convert radians to microradians (for reports)."""
    return value_rad / URAD
