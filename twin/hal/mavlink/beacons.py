"""What the served rig says unasked: its HEARTBEAT (1 Hz) to every peer that spoke to it
(or to its one peer on ``udpout``, TCP and serial), ``ATTITUDE`` (50 Hz) to the peers that
do not own the session, and the table of those peers (bounded, expired after 5 s of
silence). A mixin of :class:`~twin.hal.mavlink.server.RigServer`, on its state."""

from __future__ import annotations

import math
from typing import Any

from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import (
    CUSTOM_MODE_EXACT,
    CUSTOM_MODE_LOCKSTEP,
    CUSTOM_MODE_SLIM,
    CUSTOM_MODE_WATCHDOG,
    HEARTBEAT_PERIOD_S,
    wrap_to_pi,
)
from twin.hal.mavlink.transports import Address

__all__ = ["Beacons", "PEER_EXPIRY_S", "MAX_PEERS"]

#: A peer silent this long is forgotten, s.
PEER_EXPIRY_S = 5.0
_PEER_EXPIRY_CHECK_S = 0.1   # peers are expired this often (their age is whole seconds)
#: Peers remembered at most (least recently heard evicted).
MAX_PEERS = 8
_ATTITUDE_RATE_HZ = 50.0


class Beacons:
    """HEARTBEAT and ATTITUDE to the peers (:class:`RigServer`'s beacons)."""

    conn: Any
    twin: Any

    def _beacons(self, now: float) -> None:
        """Housekeeping's share: expire silent peers, send HEARTBEAT and ATTITUDE when due."""
        peers = self._peers
        if peers and now >= self._next_expiry:   # a few times a second, not every step
            self._next_expiry = now + _PEER_EXPIRY_CHECK_S
            for addr, seen in list(peers.items()):
                if now - seen > PEER_EXPIRY_S:
                    del peers[addr]
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self._send_heartbeat()
        if now >= self._next_attitude:
            self._next_attitude = now + 1.0 / _ATTITUDE_RATE_HZ
            owner = None if self.session is None else self.session.addr
            for addr in list(peers):
                if addr != owner:
                    self._send_attitude(addr)

    def _send_attitude(self, to: Address) -> None:
        theta, psi, dtheta, dpsi = (float(v) for v in self.twin.measured)
        self.conn.send(self.conn.mav.attitude_encode(
            int(self.twin.time * 1000) & 0xFFFFFFFF, 0.0, theta, wrap_to_pi(-psi),
            dpsi * math.sin(theta), dtheta, -dpsi * math.cos(theta)), to)

    def _send_heartbeat(self) -> None:
        base = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_HIL_ENABLED
                | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0))
        custom = ((CUSTOM_MODE_LOCKSTEP if self.lockstep else 0)
                  | (CUSTOM_MODE_EXACT if self.exact else 0)
                  | (CUSTOM_MODE_WATCHDOG if self.watchdog_latched else 0)
                  | (CUSTOM_MODE_SLIM if self.slim_capable else 0))
        status = mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY
        data = self.conn.pack([self.conn.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_HELICOPTER, mavlink2.MAV_AUTOPILOT_GENERIC, base, custom,
            status, 3)])
        targets = list(self._peers)
        if self.conn.spec.kind in ("udpout", "tcp", "serial"):
            targets = [self.conn.transport.remote] if hasattr(self.conn.transport, "remote") \
                else [self.conn.transport.device]
        for addr in targets:
            self._emit(data, addr)

    def _note_peer(self, addr: Address, now: float) -> None:
        if addr is None:
            return
        new = addr not in self._peers
        self._peers[addr] = now
        if new:
            self._next_heartbeat = 0.0  # greet a new peer at once
