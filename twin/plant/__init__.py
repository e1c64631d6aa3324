"""The plant: parameters, the MJCF model builder, the stepped :class:`Twin`, backlash, batches.

Lowest layer of ``twin``: imports only ``controllers`` (the nominal model) and MuJoCo.
"""

from twin.plant.params import PRESET_NAMES, PRESETS, HeliParams, ParameterError, load_params
from twin.plant.twin import Twin

__all__ = ["Twin", "HeliParams", "PRESETS", "PRESET_NAMES", "ParameterError", "load_params"]
