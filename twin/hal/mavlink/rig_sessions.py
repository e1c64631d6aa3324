"""The served rig's session ownership (``docs/mavlink.md``, "Sessions"): arm and disarm,
disarmed state requests, refusals of everyone but the owner, and the end of a session (its
owner's disarm, TCP close or silence, and every stop of the rig's own). A mixin of
:class:`~twin.hal.mavlink.server.RigServer`, on its state."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from twin.hal.mavlink.codec import HIL_STATE_QUATERNION
from twin.hal.mavlink.link import mavlink2
from twin.hal.mavlink.profile import DENY_IN_USE, STATE_WATCH_S
from twin.hal.mavlink.session import Session, session_nonce
from twin.hal.mavlink.transports import Address

__all__ = ["SessionKeeping", "FORMER_OWNER_S"]

log = logging.getLogger("twin.hal.mavlink.server")

#: After a stop, the former owner still gets the state this long, s.
FORMER_OWNER_S = 1.0
_REFUSAL_TEXT_PERIOD_S = 1.0  # a refused peer gets at most one STATUSTEXT per second


class SessionKeeping:
    """Who owns the rig, and what the others are told (:class:`RigServer`'s sessions)."""

    session: Session | None
    conn: Any
    stats: Any

    # ------------------------------------------------------------------ messages
    def _on_closed(self, now: float) -> None:
        """End the session at once when its owner's TCP connection closes: the owner is
        gone, and the next host must not wait out the owner-loss timeout."""
        for addr in self.conn.take_closed():
            self._peers.pop(addr, None)
            s = self.session
            if s is not None and s.addr == addr:
                log.warning("the owner's connection %s closed", addr)
                self._end_session("owner-lost", now)

    def _on_command(self, msg: Any, addr: Address, src: tuple[int, int],
                    link_id: int | None, now: float) -> None:
        if msg.target_system not in (0, self.system_id) or \
                msg.target_component not in (0, self.component_id):
            self.stats.count("command for another system")
            return
        cmd = msg.command
        if cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            self._on_state_request(msg, addr, src, link_id, now)
            return
        if cmd != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(cmd, mavlink2.MAV_RESULT_UNSUPPORTED, src, addr)
            return
        s = self.session
        owner = s is not None and s.owns(addr, src, link_id)
        if s is not None and not owner:
            what = "arm" if msg.param1 == 1.0 else "disarm"
            self._refuse(f"{what} from another host", cmd, src, addr, now)
            return
        nonce = session_nonce(msg.param2)  # 0: none (NaN, Inf, out of range, fractional)
        if msg.param1 == 1.0:
            if not nonce:
                self._ack(cmd, mavlink2.MAV_RESULT_DENIED, src, addr)
                self.stats.count("arm without a session nonce")
                return
            if s is not None and s.nonce == nonce:  # a resent arm: same session
                # an answer to a lost ACK, not a re-arm: a latched watchdog stays latched
                # (only a new session clears it), or a late duplicate of the arm would
                # give the motors back to a host that went quiet
                self._owner_heartbeat = now
                self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, src, addr, nonce)
                self._send_state()
                return
            # a lockstep session is an episode: it starts from the initial state at step 0,
            # so consecutive runs against one server reproduce sim:; a served rig that
            # failed is reopened (the arm refused while it cannot be)
            if (self.lockstep or self.plant_down is not None) and not self.reset_plant(now):
                self.stats.count("arm while the served rig is down")
                self._status(mavlink2.MAV_SEVERITY_CRITICAL,
                             f"plant down: {self.plant_down}", addr)
                self._ack(cmd, mavlink2.MAV_RESULT_DENIED, src, addr)
                return
            # param3 = 1: the host asks for the one-frame sample (H2D_S64), which a rig
            # that advertises it (CUSTOM_MODE_SLIM) sends for the session
            slim = self.slim_capable and msg.param3 == 1.0
            self._open_session(Session(addr, src, link_id, nonce, slim), now)
            self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, src, addr, nonce)
            self._send_state()
        elif msg.param1 == 0.0:
            if s is not None:
                self._end_session("disarm", now)
            self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, src, addr, nonce)
        else:
            self._ack(cmd, mavlink2.MAV_RESULT_DENIED, src, addr)

    def _on_state_request(self, msg: Any, addr: Address, src: tuple[int, int],
                          link_id: int | None, now: float) -> None:
        """``MAV_CMD_REQUEST_MESSAGE`` for the state sample (``param1`` = 115): answered
        with an ACK and the current sample (lockstep: without stepping); in real time the
        asker then gets every period's sample for :data:`STATE_WATCH_S`. While a session
        is open only its owner may ask; any other message id is unsupported."""
        cmd = msg.command
        if msg.param1 != float(HIL_STATE_QUATERNION):
            self._ack(cmd, mavlink2.MAV_RESULT_UNSUPPORTED, src, addr)
            return
        s = self.session
        if s is not None and not s.owns(addr, src, link_id):
            self._refuse("state request from another host", cmd, src, addr, now)
            return
        self._ack(cmd, mavlink2.MAV_RESULT_ACCEPTED, src, addr)
        if s is None and not self.lockstep:
            self._watchers[addr] = now + STATE_WATCH_S
        self._send_state(addr)

    def _open_session(self, session: Session, now: float) -> None:
        self.session = session
        self._watchers.clear()   # while armed, only the owner gets the state
        self.conn.priority = session.addr   # a flood from any number of others cannot starve it
        if self.lockstep:   # (reset by _on_command: an episode from the initial state)
            self._fresh = None   # the sample _step took is of the state before
            self._answer = None
        self.armed, self.watchdog_latched = True, False
        self.stop_cause = "none"
        self.command = np.zeros(2)
        self.last_command_wall = None  # outputs are zero until the first command
        if self.watchdog is not None:
            self.watchdog.disarm()
        self._owner_heartbeat = now
        self._armed_wall = now
        self.stats.armed_wall_s.append(now)
        self._former = None
        self._frozen = None
        self.sensor_fault = False
        for f in self.faults:
            f.fired = False
        self.conn.save_signing(force=True)  # an arm captured now cannot be replayed later
        log.info("armed by %s (system %d/%d%s)", session.addr, *session.src,
                 "" if session.link_id is None else f", signing link {session.link_id}")

    def _end_session(self, cause: str, now: float) -> None:
        s = self.session
        if s is None:
            return
        self.session = None
        self.conn.priority = None
        if self.watchdog is not None:
            self.watchdog.disarm()
        self.armed = False
        self.command = np.zeros(2)
        self.applied = np.zeros(2)
        if self._served_rig:
            self.twin.disarm()   # a real rig's motors go off now, not at its watchdog
        self.stop_cause = cause
        self._former = (s.addr, now)
        self.stats.stops.append({"cause": cause, "run_time_s": self.run_time(now),
                                 "wall_s": now})
        if cause == "disarm":
            log.info("disarmed by its owner")
        else:
            log.warning("disarmed: %s", cause)
            self._status(mavlink2.MAV_SEVERITY_CRITICAL, f"disarmed: {cause}", s.addr)
        self._send_state()  # the former owner sees the stop at once
        self.conn.save_signing(force=True)

    def _refuse(self, reason: str, cmd: int | None, src: tuple[int, int], addr: Address,
                now: float) -> None:
        self.stats.refuse(reason)
        last = self._refusal_text.get(addr)
        if cmd is not None or last is None or now - last > _REFUSAL_TEXT_PERIOD_S:
            self._refusal_text[addr] = now  # the reason first, so it is there at the ACK
            self._status(mavlink2.MAV_SEVERITY_WARNING,
                         "rig in use by another host: refused", addr)
        if cmd is not None:
            self._ack(cmd, mavlink2.MAV_RESULT_DENIED, src, addr, 0, progress=DENY_IN_USE)

    def _state_target(self) -> Address | None:
        s = self.session
        if s is not None:
            return s.addr
        f = self._former
        if f is not None and time.perf_counter() - f[1] < FORMER_OWNER_S:
            return f[0]
        return None

    def _live_watchers(self, owner: Address | None) -> list[Address]:
        """The disarmed hosts whose state request is still fresh (expired ones dropped;
        none while a session is open), ``owner`` left out (it gets the sample anyway)."""
        w = self._watchers
        if self.session is not None:
            w.clear()
            return []
        now = time.perf_counter()
        for addr in [a for a, until in w.items() if now >= until]:
            del w[addr]
        return [a for a in w if a != owner]
