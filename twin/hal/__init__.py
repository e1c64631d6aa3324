"""Hardware-abstraction layer: one :class:`Rig` interface, backends chosen by URI.

``sim:`` / ``sim:PRESET`` is the in-process twin; ``udpin:HOST:PORT``, ``udpout:HOST:PORT``,
``tcp:HOST:PORT`` and serial devices are MAVLink rigs (:mod:`twin.hal.mavlink`).
"""

from __future__ import annotations

from twin.hal.base import LinkLost, NotArmed, Rig, RigError, StateSample
from twin.hal.uri import open_rig

__all__ = ["Rig", "StateSample", "RigError", "LinkLost", "NotArmed", "open_rig"]
