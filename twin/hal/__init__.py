"""Hardware-abstraction layer: one :class:`Rig` interface, backends chosen by URI.

``sim:`` / ``sim:PRESET`` is the in-process twin; ``udpin:HOST:PORT``, ``udpout:HOST:PORT``,
``tcp:HOST:PORT`` and serial devices are MAVLink rigs (:mod:`twin.hal.mavlink`). Every rig
from :func:`open_rig` sits behind the shared safety layer (:mod:`twin.hal.safety`).
The served twin is :class:`twin.hal.mavlink.server.RigServer` (imports pymavlink; not re-exported).
"""

from __future__ import annotations

from twin.hal.base import (
    EnvelopeBreach,
    LatencyExceeded,
    LinkLost,
    NotArmed,
    ProfileMismatch,
    Rig,
    RigBusy,
    RigError,
    RigStopped,
    RigWatchdogTripped,
    SigningError,
    StaleState,
    StateSample,
)
from twin.hal.safety import Envelope, SafeRig
from twin.hal.uri import open_rig

__all__ = ["Rig", "StateSample", "RigError", "LinkLost", "NotArmed", "EnvelopeBreach",
           "RigWatchdogTripped", "SigningError", "Envelope", "SafeRig", "open_rig", "RigBusy",
           "RigStopped", "ProfileMismatch", "LatencyExceeded", "StaleState"]
