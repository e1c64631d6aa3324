"""Pick a rig backend from a URI, the way ``pymavlink.mavutil.mavlink_connection`` does.

Every rig returned is wrapped in the shared safety layer (:class:`~twin.hal.safety.SafeRig`).
"""

from __future__ import annotations

import os
from urllib.parse import parse_qs

import numpy as np

from twin.hal.base import Rig, RigError
from twin.hal.safety import DEFAULT_WATCHDOG_S, Envelope, SafeRig
from twin.hal.sim import SimRig
from twin.plant.params import HeliParams, resolve_params

__all__ = ["open_rig", "SIM_SCHEME", "MAVLINK_SCHEMES"]

SIM_SCHEME = "sim:"
MAVLINK_SCHEMES = ("udpin:", "udpout:", "udp:", "tcp:", "serial:", "/dev/", "COM")


def open_rig(
    uri: str,
    *,
    params: str | HeliParams | None = None,
    backlash: bool = True,
    initial_state: np.ndarray | None = None,
    signing_key_file: str | os.PathLike[str] | None = None,
    envelope: Envelope | None = None,
    watchdog_s: float | None = DEFAULT_WATCHDOG_S,
) -> Rig:
    """Construct (not yet open) the rig named by ``uri``, wrapped in the safety layer.

    Parameters
    ----------
    uri
        ``sim:`` (twin with ``params``), ``sim:PRESET_OR_TOML``, or a MAVLink address:
        ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``, a serial device
        (``/dev/ttyUSB0[:BAUD]``). A MAVLink URI may end in ``?signing_key_file=PATH``.
    params
        Plant parameters for ``sim:``; for a MAVLink rig, the parameters of the
        physical rig (its period and voltage limits feed the link and the safety layer).
    backlash
        Gear slack on the twin (``sim:`` only).
    initial_state
        Start state of the twin (``sim:`` only), rad and rad/s.
    signing_key_file
        File holding the MAVLink 2 signing key (MAVLink rigs only; never a literal key).
    envelope
        Safety envelope (default: the pitch stops of the parameters, 2 deg margin).
    watchdog_s
        Host watchdog on the rig clock, s (None: off).

    Returns
    -------
    SafeRig
        The backend behind the safety layer.
    """
    if uri.startswith(SIM_SCHEME):
        spec = uri[len(SIM_SCHEME):] or (params if params is not None else "paper")
        backend: Rig = SimRig(resolve_params(spec), backlash=backlash,
                              initial_state=initial_state)
    elif uri.startswith(MAVLINK_SCHEMES):
        from twin.hal.mavlink import MavlinkRig  # pymavlink stays inside the backend
        from twin.hal.mavlink_link import load_signing_key

        base, _, query = uri.partition("?")
        options = {k: v[-1] for k, v in parse_qs(query).items()}
        unknown = set(options) - {"signing_key_file"}
        if unknown:
            raise RigError(f"unknown rig URI option(s) {sorted(unknown)} in {uri!r}")
        key_file = options.get("signing_key_file", signing_key_file)
        key = None if key_file is None else load_signing_key(key_file)
        backend = MavlinkRig(base, resolve_params(params if params is not None else "paper"),
                             signing_key=key)
    else:
        raise RigError(f"unsupported rig URI {uri!r}: expected sim:[PRESET], "
                       "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or a serial device")
    return SafeRig(backend, envelope=envelope, watchdog_s=watchdog_s)
