"""The twin served as a MAVLink rig (``heli2dof rig --listen ...``).

Two modes:

- **lockstep** (PX4-SITL style): the twin steps exactly one control period for each
  ``HIL_ACTUATOR_CONTROLS`` whose step index equals the twin's; a duplicate of the previous
  step's command only re-sends the state (so a lost state packet can be recovered without
  stepping twice). Time stands still between commands. Each arm (from disarmed) starts an
  episode: the twin is reset to its initial state at step 0.
- **free-running**: the twin steps at the preset's control rate on the wall clock (coarse
  sleep, then a short spin to the deadline) and applies the latest command; the period
  jitter and overruns are measured (:meth:`ServerStats.timing`).

In both modes the rig's own watchdog zeroes the motor voltages when the owner's last
actuator message is older than ``watchdog_s`` (50 ms) and latches them at zero until a
re-arm. Before arming, and from any system other than the one that armed it, actuator
messages move nothing. Garbage (bad frames, unknown messages, wrong system ids, NaN or
out-of-range controls) is counted and ignored or clamped; the server keeps serving.

It binds to loopback unless ``allow_remote`` is set. Any peer that sends it a valid
message (a ground station's HEARTBEAT, say) gets its HEARTBEAT (1 Hz), ``ATTITUDE``
(50 Hz) and the state stream.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.errors import TwinError
from twin.hal.base import RigError
from twin.hal.mavlink_link import Address, MavConnection, is_loopback, mavlink2
from twin.hal.mavlink_profile import (
    ACTIVE_ARMED,
    ACTIVE_WATCHDOG,
    CUSTOM_MODE_EXACT,
    CUSTOM_MODE_LOCKSTEP,
    CUSTOM_MODE_WATCHDOG,
    EXACT_STATE_ARRAY_ID,
    EXACT_STATE_NAME,
    FLAG_EXACT_VOLTS,
    HEARTBEAT_LOSS_S,
    HEARTBEAT_PERIOD_S,
    RIG_COMPONENT_ID,
    RIG_SYSTEM_ID,
    RIG_WATCHDOG_S,
    WATCHDOG_MARGIN_S,
    euler_to_quaternion,
    full_scale,
    join3,
    split3,
    step_to_usec,
    usec_to_step,
    wrap_to_pi,
)
from twin.plant.params import HeliParams, resolve_params
from twin.plant.twin import Twin

__all__ = ["RigServer", "ServerStats", "timing_summary"]

log = logging.getLogger(__name__)

_PEER_EXPIRY_S = 5.0
_MAX_PEERS = 8
_ATTITUDE_RATE_HZ = 50.0
_SPIN_S = 0.0008  # sleep until this close to a deadline, then spin (sleep overshoots)
_TIMING_CAPACITY = 1 << 20


def timing_summary(starts: np.ndarray, period: float, overruns: int) -> dict[str, float]:
    """Period jitter of a free-running loop from its cycle start times.

    Parameters
    ----------
    starts
        Wall-clock start time of each cycle, s.
    period
        Nominal period, s.
    overruns
        Cycles whose work ended after the next cycle was due.

    Returns
    -------
    dict
        ``cycles``, ``period_s``, ``mean_period_s`` and the absolute period error
        ``|dt - period|`` percentiles ``jitter_p50_s``, ``jitter_p99_s``, ``jitter_max_s``,
        plus ``overruns``.
    """
    dt = np.diff(np.asarray(starts, dtype=float))
    if dt.size == 0:
        return {"cycles": int(len(starts)), "period_s": period, "overruns": int(overruns)}
    err = np.abs(dt - period)
    return {
        "cycles": int(len(starts)),
        "period_s": period,
        "mean_period_s": float(np.mean(dt)),
        "jitter_p50_s": float(np.percentile(err, 50)),
        "jitter_p99_s": float(np.percentile(err, 99)),
        "jitter_max_s": float(np.max(err)),
        "overruns": int(overruns),
    }


@dataclass
class ServerStats:
    """What the served twin did (counters, watchdog events, loop timing)."""

    steps: int = 0
    ignored: dict[str, int] = field(default_factory=dict)   #: reason -> count
    clamped: int = 0
    watchdog_trips: list[dict[str, float]] = field(default_factory=list)
    overruns: int = 0
    period: float = 0.0
    _starts: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _n: int = 0

    def count(self, reason: str) -> None:
        """Count one ignored message under ``reason``."""
        self.ignored[reason] = self.ignored.get(reason, 0) + 1

    def timing(self) -> dict[str, float]:
        """Free-running loop jitter (:func:`timing_summary`) of the recorded cycles."""
        n = min(self._n, len(self._starts))
        if self._n > len(self._starts):
            k = self._n % len(self._starts)
            starts = np.concatenate((self._starts[k:], self._starts[:k]))
        else:
            starts = self._starts[:n]
        return timing_summary(starts, self.period, self.overruns)


class RigServer:
    """Serve a :class:`~twin.plant.twin.Twin` over MAVLink 2 following ``docs/mavlink.md``.

    Parameters
    ----------
    listen
        ``udpin:HOST:PORT`` (bind and answer whoever talks to it), ``udpout:HOST:PORT`` or
        ``tcp:HOST:PORT``.
    params
        Preset name, TOML path or parameters of the served plant.
    lockstep
        Step once per actuator message instead of in real time.
    signing_key
        32-byte MAVLink 2 signing key; unsigned, wrongly signed and replayed packets are
        then rejected.
    backlash
        Model the gear slack.
    initial_state
        [theta, psi, theta_dot, psi_dot] at start, rad and rad/s (default level, at rest).
    watchdog_s
        Rig watchdog: zero and latch the outputs this long after the last command, s.
    allow_remote
        Permit binding to a non-loopback address.
    exact
        Send the float64 state supplement (``H2D_X64``) for bit-exact lockstep.

    Raises
    ------
    RigError
        On a non-loopback bind without ``allow_remote``.
    """

    def __init__(
        self,
        listen: str,
        params: str | HeliParams = "paper",
        *,
        lockstep: bool = False,
        signing_key: bytes | None = None,
        backlash: bool = True,
        initial_state: np.ndarray | None = None,
        watchdog_s: float = RIG_WATCHDOG_S,
        allow_remote: bool = False,
        exact: bool = True,
        system_id: int = RIG_SYSTEM_ID,
        component_id: int = RIG_COMPONENT_ID,
    ) -> None:
        self.params = resolve_params(params)
        self.twin = Twin(self.params, backlash=backlash)
        self.period = self.twin.control_period
        self.lockstep = bool(lockstep)
        self.exact = bool(exact)
        self.watchdog_s = float(watchdog_s)
        self.initial_state = (np.zeros(4) if initial_state is None
                              else np.asarray(initial_state, dtype=float))
        self.twin.reset(*self.initial_state)
        self.limits = self.params.voltage_limits
        self.scale = full_scale(self.limits)
        self.system_id, self.component_id = system_id, component_id
        self.conn = MavConnection(listen, system_id=system_id, component_id=component_id,
                                  signing_key=signing_key, link_id=1)
        host = self.conn.spec.host
        if self.conn.spec.kind in ("udpin", "udpout") and not allow_remote \
                and not is_loopback(host):
            self.conn.close()
            raise RigError(f"refusing to serve on non-loopback {host!r} (allow_remote=False)")
        self.stats = ServerStats(period=self.period,
                                 _starts=np.zeros(_TIMING_CAPACITY))
        self.armed = False
        self.watchdog_latched = False
        self.owner: tuple[int, int] | None = None
        self.owner_addr: Address = None
        self.command = np.zeros(2)      #: latest valid command, V (before arming logic)
        self.applied = np.zeros(2)      #: motor voltages applied during the last period, V
        self.last_command_wall: float | None = None
        self._owner_heartbeat = 0.0
        self._peers: dict[Any, float] = {}
        self._next_heartbeat = 0.0
        self._next_attitude = 0.0
        self._lock = threading.Lock()
        self.ready = threading.Event()

    # ------------------------------------------------------------------ public
    def serve(self, stop: threading.Event | None = None, duration: float | None = None
              ) -> ServerStats:
        """Serve until ``stop`` is set or ``duration`` (s of wall time) has passed.

        Returns
        -------
        ServerStats
            Counters, watchdog trips and (free-running) loop timing.
        """
        stop = stop or threading.Event()
        t_end = math.inf if duration is None else time.perf_counter() + duration
        log.info("serving the %s twin on %s (%s, signing %s)", self.params.name,
                 self.conn.uri, "lockstep" if self.lockstep else
                 f"free-running at {1.0 / self.period:g} Hz", "on" if self.conn.signed
                 else "off")
        self.ready.set()
        try:
            if self.lockstep:
                self._serve_lockstep(stop, t_end)
            else:
                self._serve_free(stop, t_end)
        finally:
            self.armed = False
            self.applied = np.zeros(2)
        if not self.lockstep:
            log.info("free-running timing: %s", self.stats.timing())
        return self.stats

    def close(self) -> None:
        """Zero the outputs and release the socket."""
        self.armed = False
        self.applied = np.zeros(2)
        self.conn.close()

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the server's socket is bound to."""
        return self.conn.transport.sock.getsockname()[:2]

    @property
    def outputs_live(self) -> bool:
        """True while commands reach the motors (armed and the watchdog not latched)."""
        return self.armed and not self.watchdog_latched

    # ------------------------------------------------------------------ loops
    def _serve_lockstep(self, stop: threading.Event, t_end: float) -> None:
        while not stop.is_set() and time.perf_counter() < t_end:
            timeout = 0.005
            if self.armed and not self.watchdog_latched and self.last_command_wall is not None:
                due = (self.last_command_wall + self.watchdog_s - WATCHDOG_MARGIN_S
                       - time.perf_counter())
                timeout = min(timeout, max(due, 0.0))
            msgs = self.conn.poll(timeout)
            now = time.perf_counter()
            for msg, addr in msgs:
                self._handle(msg, addr, now)
            self._housekeeping(time.perf_counter())

    def _serve_free(self, stop: threading.Event, t_end: float) -> None:
        T = self.period
        st = self.stats
        deadline = time.perf_counter()
        while not stop.is_set() and deadline < t_end:
            start = time.perf_counter()
            st._starts[st._n % len(st._starts)] = start
            st._n += 1
            for msg, addr in self.conn.poll(0.0):
                self._handle(msg, addr, start)
            self._housekeeping(start)
            self._step(self.command if self.outputs_live else np.zeros(2))
            self._send_state()
            end = time.perf_counter()
            deadline += T
            if end > deadline:
                st.overruns += 1
                if end > deadline + T:  # missed whole ticks: re-anchor, do not burst
                    deadline += T * math.floor((end - deadline) / T)
            remaining = deadline - time.perf_counter()
            if remaining > _SPIN_S:
                time.sleep(remaining - _SPIN_S)
            while time.perf_counter() < deadline:
                pass

    # ------------------------------------------------------------------ messages
    def _handle(self, msg: Any, addr: Address, now: float) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self._note_peer(addr, now)
        if kind == "HEARTBEAT":
            if src == self.owner:
                self._owner_heartbeat = now
        elif kind == "COMMAND_LONG":
            self._on_command(msg, src, addr, now)
        elif kind == "HIL_ACTUATOR_CONTROLS":
            self._on_actuators(msg, src, now)
        else:
            self.stats.count(f"unhandled {kind}")

    def _on_command(self, msg: Any, src: tuple[int, int], addr: Address, now: float) -> None:
        if msg.target_system not in (0, self.system_id) or \
                msg.target_component not in (0, self.component_id):
            self.stats.count("command for another system")
            return
        if msg.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(msg.command, mavlink2.MAV_RESULT_UNSUPPORTED, src, addr)
            return
        p1 = msg.param1
        if p1 == 1.0:
            if self.armed and self.owner not in (None, src):
                self.stats.count("arm from a second system")
                self._ack(msg.command, mavlink2.MAV_RESULT_DENIED, src, addr)
                return
            self.owner, self.owner_addr = src, addr
            if self.lockstep and not self.armed:
                # a lockstep session is an episode: it starts from the initial state at
                # step 0, so consecutive runs against one server reproduce sim:
                self.twin.reset(*self.initial_state)
            self.armed, self.watchdog_latched = True, False
            self.command = np.zeros(2)
            # outputs are zero until the first command, which starts the watchdog
            self.last_command_wall = None
            self._owner_heartbeat = now
            log.info("armed by system %d/%d", *src)
            self._ack(msg.command, mavlink2.MAV_RESULT_ACCEPTED, src, addr)
            self._send_state()
        elif p1 == 0.0:
            if self.armed and src != self.owner:
                self.stats.count("disarm from a second system")
                self._ack(msg.command, mavlink2.MAV_RESULT_DENIED, src, addr)
                return
            self._disarm("disarm command")
            self._ack(msg.command, mavlink2.MAV_RESULT_ACCEPTED, src, addr)
        else:
            self._ack(msg.command, mavlink2.MAV_RESULT_DENIED, src, addr)

    def _on_actuators(self, msg: Any, src: tuple[int, int], now: float) -> None:
        if not self.armed:
            self.stats.count("actuators while disarmed")
            return
        if src != self.owner:
            self.stats.count("actuators from a non-owner")
            return
        volts = self._decode_volts(msg)
        if volts is None:
            return
        self.last_command_wall = now
        if not msg.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED:
            volts = np.zeros(2)
        if self.watchdog_latched:
            volts = np.zeros(2)
        if not self.lockstep:
            self.command = volts
            return
        k = usec_to_step(msg.time_usec, self.period)
        if k == self.twin.steps:
            self.command = volts
            self._step(volts)
            self._send_state()
        elif k == self.twin.steps - 1:
            self._send_state()  # duplicate: the host missed our state; do not step twice
        else:
            self.stats.count("stale step index")

    def _decode_volts(self, msg: Any) -> np.ndarray | None:
        c = np.asarray(msg.controls[:8], dtype=float)
        if not np.all(np.isfinite(c[:2])):
            self.stats.count("non-finite controls")
            return None
        n = np.clip(c[:2], -1.0, 1.0)
        if np.any(n != c[:2]):
            self.stats.clamped += 1
        volts = n * self.scale
        if msg.flags & FLAG_EXACT_VOLTS:
            exact = join3(c[2:8].reshape(3, 2))
            # the supplement must agree with the standard field (else it is garbage)
            if np.all(np.isfinite(exact)) and np.all(
                    np.abs(exact - volts) <= 1e-6 * self.scale):
                volts = exact
            else:
                self.stats.count("inconsistent exact volts")
        return np.clip(volts, -self.limits, self.limits)

    # ------------------------------------------------------------------ state out
    def _step(self, volts: np.ndarray) -> None:
        self.applied = np.asarray(volts, dtype=float)
        try:
            self.twin.step(self.applied)
        except TwinError as exc:
            log.error("twin failed (%s); resetting it disarmed", exc)
            self._disarm("twin failure")
            self.twin.reset(*self.initial_state)
            return
        self.stats.steps += 1

    def _targets(self) -> list[Address] | None:
        if self.conn.spec.kind != "udpin":
            return None  # the transport's own peer
        return list(self._peers)

    def _send_state(self) -> None:
        to = self._targets()
        if to is not None and not to:
            return
        tw = self.twin
        usec = step_to_usec(tw.steps, self.period)
        meas, tau, true = tw.measured, tw.tau, tw.state
        if self.exact:
            values = np.concatenate(([tw.time], meas, tau, self.applied, true))
            data = split3(values).reshape(-1).tolist()
            self.conn.send(self.conn.mav.debug_float_array_encode(
                usec, EXACT_STATE_NAME.encode(), EXACT_STATE_ARRAY_ID,
                data + [0.0] * (58 - len(data))), to)
        active = ((ACTIVE_ARMED if self.armed else 0)
                  | (ACTIVE_WATCHDOG if self.watchdog_latched else 0)
                  | (0b11 if self.outputs_live else 0))
        act = [float(tau[0]), float(tau[1]), float(self.applied[0]), float(self.applied[1])]
        self.conn.send(self.conn.mav.actuator_output_status_encode(
            usec, active, act + [0.0] * 28), to)
        theta, psi, dtheta, dpsi = (float(v) for v in meas)
        yaw_rate_ned = -dpsi
        q = euler_to_quaternion(theta, wrap_to_pi(-psi))
        self.conn.send(self.conn.mav.hil_state_quaternion_encode(
            usec, q, -yaw_rate_ned * math.sin(theta), dtheta, yaw_rate_ned * math.cos(theta),
            0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0), to)

    def _send_attitude(self, to: list[Address] | None) -> None:
        theta, psi, dtheta, dpsi = (float(v) for v in self.twin.measured)
        self.conn.send(self.conn.mav.attitude_encode(
            int(self.twin.time * 1000) & 0xFFFFFFFF, 0.0, theta, wrap_to_pi(-psi),
            dpsi * math.sin(theta), dtheta, -dpsi * math.cos(theta)), to)

    def _ack(self, command: int, result: int, dest: tuple[int, int], addr: Address) -> None:
        to = None if self.conn.spec.kind != "udpin" or addr is None else [addr]
        self.conn.send(self.conn.mav.command_ack_encode(
            command, result, 0, 0, dest[0], dest[1]), to)

    # ------------------------------------------------------------------ housekeeping
    def _housekeeping(self, now: float) -> None:
        if self.armed and not self.watchdog_latched and self.last_command_wall is not None:
            age = now - self.last_command_wall
            # free-running: the coming period must not run on a command older than the limit;
            # lockstep: trip a scheduling margin early so that the zeroing lands within it
            horizon = WATCHDOG_MARGIN_S if self.lockstep else self.period
            if age + horizon > self.watchdog_s:
                self.watchdog_latched = True
                self.command = np.zeros(2)
                self.applied = np.zeros(2)
                self.stats.watchdog_trips.append({"wall_s": now, "command_age_s": age})
                log.warning("rig watchdog: no actuator message for %.1f ms; outputs zeroed "
                            "and latched until re-arm", 1e3 * age)
                self._send_state()
        if self.armed and now - self._owner_heartbeat > HEARTBEAT_LOSS_S:
            self._disarm("owner heartbeat lost")
        for addr, seen in list(self._peers.items()):
            if now - seen > _PEER_EXPIRY_S:
                del self._peers[addr]
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self._send_heartbeat()
        if now >= self._next_attitude:
            self._next_attitude = now + 1.0 / _ATTITUDE_RATE_HZ
            to = self._targets()
            if to is None or to:
                self._send_attitude(to)

    def _send_heartbeat(self) -> None:
        to = self._targets()
        if to is not None and not to:
            return
        base = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_HIL_ENABLED
                | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0))
        custom = ((CUSTOM_MODE_LOCKSTEP if self.lockstep else 0)
                  | (CUSTOM_MODE_EXACT if self.exact else 0)
                  | (CUSTOM_MODE_WATCHDOG if self.watchdog_latched else 0))
        status = mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY
        self.conn.send(self.conn.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_HELICOPTER, mavlink2.MAV_AUTOPILOT_GENERIC, base, custom,
            status, 3), to)

    def _note_peer(self, addr: Address, now: float) -> None:
        if addr is None:
            return
        if addr in self._peers:
            self._peers[addr] = now
        elif len(self._peers) < _MAX_PEERS:
            self._peers[addr] = now
            self._next_heartbeat = 0.0  # greet a new peer at once

    def _disarm(self, why: str) -> None:
        if self.armed:
            log.info("disarmed: %s", why)
        self.armed = False
        self.command = np.zeros(2)
        self.applied = np.zeros(2)
