"""Control laws for fast steering mirrors: PID, PID+DOB and PID+ARC behind one interface.

Pure numpy/scipy; no ROS. Every law is configured from frozen dataclasses (`LoopConfig` for
what all modes share, one section per law), steps on arrays over axes (and lanes), resets,
and hands its state over for bumpless switching. Modes are registered by name:

    >>> from fsm_control import ControllerConfig, ModeSwitcher
    >>> ctl = ModeSwitcher(config=ControllerConfig(mode='arc'))
    >>> u = ctl.step([1e-5, -2e-5])       # measured tip/tilt [rad] -> command [V]
"""

from fsm_control.analysis import LoopAnalysis, nominal_plant
from fsm_control.base import ControlLaw, Handover, LawStats
from fsm_control.config import FeedbackConfig, LoopConfig, PidConfig, VelocityConfig
from fsm_control.errors import ConfigError, ControlError, UnknownModeError
from fsm_control.lti import DiscreteSS, Margins, linearize
from fsm_control.model import NominalModel, alpha_for_damping
from fsm_control.registry import create, law_class, modes
from fsm_control.switching import ControllerConfig, ModeSwitcher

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
