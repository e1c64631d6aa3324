"""Pick a rig backend from a URI, the way ``pymavlink.mavutil.mavlink_connection`` does."""

from __future__ import annotations

import numpy as np

from twin.hal.base import Rig, RigError
from twin.hal.sim import SimRig
from twin.params import HeliParams, resolve_params

__all__ = ["open_rig", "SIM_SCHEME"]

SIM_SCHEME = "sim:"


def open_rig(
    uri: str,
    *,
    params: str | HeliParams | None = None,
    backlash: bool = True,
    initial_state: np.ndarray | None = None,
) -> Rig:
    """Construct (not yet open) the rig named by ``uri``.

    Parameters
    ----------
    uri
        ``sim:`` (twin with ``params``), ``sim:PRESET_OR_TOML`` or a MAVLink address.
    params
        Plant parameters for ``sim:``; for a MAVLink rig, the parameters of the
        physical rig (its voltage limits feed the safety layer).
    backlash
        Gear slack on the twin (``sim:`` only).
    initial_state
        Start state of the twin (``sim:`` only), rad and rad/s.
    """
    if uri.startswith(SIM_SCHEME):
        spec = uri[len(SIM_SCHEME):] or (params if params is not None else "paper")
        return SimRig(resolve_params(spec), backlash=backlash, initial_state=initial_state)
    raise RigError(f"unsupported rig URI {uri!r}: expected 'sim:[PRESET]'")
