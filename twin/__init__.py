"""heli2dof twin: MuJoCo digital twin of the Quanser 2-DOF helicopter."""

from twin.errors import NonFiniteCommand, SimulationUnstable, TimingError, TwinError
from twin.plant.params import PRESET_NAMES, PRESETS, HeliParams, ParameterError, load_params
from twin.plant.twin import Twin

__all__ = [
    "Twin", "HeliParams", "PRESETS", "PRESET_NAMES", "ParameterError", "load_params",
    "TwinError", "NonFiniteCommand", "SimulationUnstable", "TimingError",
]
__version__ = "0.1.0"
