"""Voice-coil fast steering mirror simulator (paper equation 1), pure numpy/scipy core.

`PlantConfig` describes the true mirror (it may differ from the controller's nominal model),
`linear_plant` gives its exact discrete period model, `MirrorPlant` simulates lanes x axes
with saturation, sensor noise, quantization and latency. The ROS node lives in `node.py`.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fsm_plant_sim.config import PlantConfig, Resonance, SensorConfig, TransferModel
    from fsm_plant_sim.errors import PlantError
    from fsm_plant_sim.model import LinearPlant, linear_plant, true_transfer
    from fsm_plant_sim.plant import MirrorPlant, noise_generator

#: Public name -> its module: imported on first use, so a console entry of this package
#: (the node shim) runs before numpy and scipy load.
_WHERE = {
    'LinearPlant': 'fsm_plant_sim.model',
    'MirrorPlant': 'fsm_plant_sim.plant',
    'PlantConfig': 'fsm_plant_sim.config',
    'PlantError': 'fsm_plant_sim.errors',
    'Resonance': 'fsm_plant_sim.config',
    'SensorConfig': 'fsm_plant_sim.config',
    'TransferModel': 'fsm_plant_sim.config',
    'linear_plant': 'fsm_plant_sim.model',
    'noise_generator': 'fsm_plant_sim.plant',
    'true_transfer': 'fsm_plant_sim.model',
}

__all__ = [
    'LinearPlant',
    'MirrorPlant',
    'PlantConfig',
    'PlantError',
    'Resonance',
    'SensorConfig',
    'TransferModel',
    'linear_plant',
    'noise_generator',
    'true_transfer',
]


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(_WHERE[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value
