"""Topic contract of the FSM suite.

Everything that talks ROS imports this package: topic names, message types, QoS profiles,
units, frame ids and the validated conversions between numpy arrays (one value per axis:
tip, tilt) and common_interfaces messages. Only common_interfaces types travel, so any ROS 2
stack can talk to the suite without building it.
"""

from fsm_msgs_py.errors import ContractError, NonFiniteError, ShapeError, StampError
from fsm_msgs_py.units import AXES, N_AXES

__all__ = ['AXES', 'N_AXES', 'ContractError', 'NonFiniteError', 'ShapeError', 'StampError']
