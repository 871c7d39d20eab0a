"""Control laws for fast steering mirrors: PID, PID+DOB and PID+ARC behind one interface.

Pure numpy/scipy; no ROS. Every law is configured from frozen dataclasses (`LoopConfig` for
what all modes share, one section per law), steps on arrays over axes (and lanes), resets,
and hands its state over for bumpless switching. Modes are registered by name:

    >>> from fsm_control import ControllerConfig, ModeSwitcher
    >>> ctl = ModeSwitcher(config=ControllerConfig(mode='arc'))
    >>> u = ctl.step([1e-5, -2e-5])       # measured tip/tilt [rad] -> command [V]
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fsm_control.base import ControlLaw, Handover, LawStats
    from fsm_control.config import FeedbackConfig, LoopConfig, PidConfig, VelocityConfig
    from fsm_control.errors import ConfigError, ControlError, UnknownModeError
    from fsm_control.loop_analysis import LoopAnalysis, nominal_plant
    from fsm_control.lti import DiscreteSS, Margins, linearize
    from fsm_control.nominal import NominalModel, alpha_for_damping
    from fsm_control.registry import create, law_class, modes
    from fsm_control.switching import ControllerConfig, ModeSwitcher

#: Public name -> its module: imported on first use, so a console entry of this package
#: (the node shim) runs before numpy and scipy load.
_WHERE = {
    'ConfigError': 'fsm_control.errors',
    'ControlError': 'fsm_control.errors',
    'ControlLaw': 'fsm_control.base',
    'ControllerConfig': 'fsm_control.switching',
    'DiscreteSS': 'fsm_control.lti',
    'FeedbackConfig': 'fsm_control.config',
    'Handover': 'fsm_control.base',
    'LawStats': 'fsm_control.base',
    'LoopAnalysis': 'fsm_control.loop_analysis',
    'LoopConfig': 'fsm_control.config',
    'Margins': 'fsm_control.lti',
    'ModeSwitcher': 'fsm_control.switching',
    'NominalModel': 'fsm_control.nominal',
    'PidConfig': 'fsm_control.config',
    'UnknownModeError': 'fsm_control.errors',
    'VelocityConfig': 'fsm_control.config',
    'alpha_for_damping': 'fsm_control.nominal',
    'create': 'fsm_control.registry',
    'law_class': 'fsm_control.registry',
    'linearize': 'fsm_control.lti',
    'modes': 'fsm_control.registry',
    'nominal_plant': 'fsm_control.loop_analysis',
}

__all__ = [
    'ConfigError',
    'ControlError',
    'ControlLaw',
    'ControllerConfig',
    'DiscreteSS',
    'FeedbackConfig',
    'Handover',
    'LawStats',
    'LoopAnalysis',
    'LoopConfig',
    'Margins',
    'ModeSwitcher',
    'NominalModel',
    'PidConfig',
    'UnknownModeError',
    'VelocityConfig',
    'alpha_for_damping',
    'create',
    'law_class',
    'linearize',
    'modes',
    'nominal_plant',
]


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(_WHERE[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value
