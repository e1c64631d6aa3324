"""The MAVLink rig path (``docs/mavlink.md``): both ends of the link, one idea per module.

========================== ==================================================================
module                     what
========================== ==================================================================
:mod:`.profile`            the heli2dof profile: ids, timing constants, bits, units, the
                           exact float64 channels (the source of truth of the docs' tables)
:mod:`.codec`              the wire codec: MAVLink 2 framing constants (defined here once)
                           and the hand-written framing of the four per-step messages
:mod:`.signing`            MAVLink 2 signing: keys, timestamps, freshness, persisted state
:mod:`.bounded`            the LRU tables every peer-keyed table uses
:mod:`.transports`         UDP in/out, TCP client/server, serial; the URI parser
:mod:`.link`               :class:`~.link.MavConnection`: a transport with its codec, the
                           frame budgets (the priority peer and the others), the frame
                           cutter, signature checks, adaptive spinning
:mod:`.faults`             injected faults: the link's as a transport decorator
                           (:class:`~.faults.FaultyTransport`)
:mod:`.session`            who owns the armed rig (endpoint, ids, signing link, nonce)
:mod:`.stepping`           the rig server's stepping modes: lockstep and free-running
:mod:`.server`             :class:`~.server.RigServer`: the served twin's messages, session
                           handling, samples and housekeeping
:mod:`.host`               :class:`~.host.MavlinkRig`: the host-side rig behind the ``Rig``
                           interface
========================== ==================================================================

It imports nothing above :mod:`twin.hal` (an import-linter contract). ``MavlinkRig`` and
``RigServer`` are importable from here; pymavlink is imported once one of them is.
"""

from __future__ import annotations

from typing import Any

__all__ = ["MavlinkRig", "RigServer"]


def __getattr__(name: str) -> Any:
    # lazily: a user of the profile or the codec does not import the server's MuJoCo twin
    if name == "MavlinkRig":
        from twin.hal.mavlink.host import MavlinkRig
        return MavlinkRig
    if name == "RigServer":
        from twin.hal.mavlink.server import RigServer
        return RigServer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
