"""Voice-coil fast steering mirror simulator (paper equation 1), pure numpy/scipy core.

`PlantConfig` describes the true mirror (it may differ from the controller's nominal model),
`linear_plant` gives its exact discrete period model, `MirrorPlant` simulates lanes x axes
with saturation, sensor noise, quantization and latency. The ROS node lives in `node.py`.
"""

from fsm_plant_sim.config import PlantConfig, Resonance, SensorConfig, TransferModel
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.model import LinearPlant, linear_plant, true_transfer
from fsm_plant_sim.plant import MirrorPlant, noise_generator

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
