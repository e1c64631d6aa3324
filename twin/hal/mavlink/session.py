"""The session: who owns the armed rig.

An arm opens a session owned by the arming endpoint: its transport address (UDP address
and port, TCP connection, serial line), its MAVLink system/component ids, its signing link
id when signed, and the session nonce it sent (``docs/mavlink.md``, "Sessions"). While it
lasts, only the owner's messages count; the rig server refuses everyone else's, and the link
gives the owner priority (:attr:`~twin.hal.mavlink.link.MavConnection.priority`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twin.hal.mavlink.transports import Address

__all__ = ["Session", "session_nonce", "NONCE_LIMIT"]

#: Session nonces are integers in [1, NONCE_LIMIT): exact in a float32 field.
NONCE_LIMIT = 1 << 24


def session_nonce(value: float) -> int:
    """The session nonce a COMMAND_LONG's ``param2`` carries: an integer in [1, 2^24), else
    0 (NaN, Inf, a fraction or out of range: never converted, so never an error)."""
    if math.isfinite(value) and 1.0 <= value < float(NONCE_LIMIT) and value == int(value):
        return int(value)
    return 0


@dataclass(frozen=True)
class Session:
    """The host that armed the rig: endpoint, identity, signing link and nonce."""

    addr: Address
    src: tuple[int, int]
    link_id: int | None
    nonce: int
    #: the owner asked for the one-frame sample (``H2D_S64``) and the rig sends it
    slim: bool = False

    def owns(self, addr: Address, src: tuple[int, int], link_id: int | None) -> bool:
        """True if a message from ``addr``/``src``/``link_id`` is the owner's."""
        return addr == self.addr and src == self.src and link_id == self.link_id
