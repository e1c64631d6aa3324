"""MAVLink rig backend: a lab rig (or the served twin) behind the :class:`Rig` API.

The profile is in ``docs/mavlink.md`` and :mod:`twin.hal.mavlink_profile`. In short:

- host -> rig: ``HIL_ACTUATOR_CONTROLS`` (``controls[0..1]`` = V / full scale, ``mode``
  with ``MAV_MODE_FLAG_SAFETY_ARMED``, ``flags`` with ``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``;
  ``time_usec`` carries the step index), ``COMMAND_LONG`` 400 to arm/disarm (answered by
  ``COMMAND_ACK``), ``HEARTBEAT`` at 1 Hz;
- rig -> host: ``HIL_STATE_QUATERNION`` (or ``ATTITUDE``), ``ACTUATOR_OUTPUT_STATUS``
  (applied volts), ``HEARTBEAT`` at 1 Hz, and from the served twin the exact float64
  state supplement ``DEBUG_FLOAT_ARRAY`` ``H2D_X64``.

Lockstep (announced by the rig's HEARTBEAT ``custom_mode``) is detected at ``open``:
``write`` then sends the command for the step just read, and ``read`` waits for the next
step's state, re-sending the command if the state is late. The link is declared lost
(:class:`~twin.hal.base.LinkLost`) after 3.5 s without a HEARTBEAT or 0.5 s without the
awaited state sample.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np

from twin.hal.base import LinkLost, NotArmed, RigError, RigWatchdogTripped, StateSample
from twin.hal.mavlink_link import MavConnection, mavlink2
from twin.hal.mavlink_profile import (
    ACTIVE_ARMED,
    ACTIVE_WATCHDOG,
    CUSTOM_MODE_EXACT,
    CUSTOM_MODE_LOCKSTEP,
    EXACT_STATE_NAME,
    FLAG_EXACT_VOLTS,
    HEARTBEAT_LOSS_S,
    HEARTBEAT_PERIOD_S,
    HOST_COMPONENT_ID,
    HOST_SYSTEM_ID,
    STATE_TIMEOUT_S,
    full_scale,
    join3,
    quaternion_to_pitch_yaw,
    split3,
    step_to_usec,
    usec_to_step,
    wrap_to_pi,
)
from twin.plant.params import HeliParams

__all__ = ["MavlinkRig"]

log = logging.getLogger(__name__)

_RESEND_S = 0.02      # lockstep: re-send the command if the next state is this late
_ACK_TIMEOUT_S = 0.5
_ACK_TRIES = 3
_N_EXACT = 13         # doubles in the H2D_X64 supplement


class MavlinkRig:
    """A MAVLink-speaking 2-DOF helicopter.

    Parameters
    ----------
    uri
        ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT`` or a serial device.
    params
        Parameters of the physical rig: its control period and voltage limits (the full
        scale of the normalised controls) must match the rig's.
    signing_key
        32-byte MAVLink 2 signing key (see :func:`~twin.hal.mavlink_link.load_signing_key`).
    connect_timeout
        How long ``open`` waits for the rig's HEARTBEAT, s.
    state_timeout
        How long ``read`` waits for the awaited state before :class:`LinkLost`, s.
    heartbeat_loss
        Link lost after this long without a rig HEARTBEAT, s.
    system_id, component_id
        The host's MAVLink identity.

    Attributes
    ----------
    lockstep
        Whether the rig steps per command (from its HEARTBEAT).
    exact
        Whether the rig sends the exact float64 state supplement.
    rig_id
        (system, component) of the rig, learnt from its HEARTBEAT.
    """

    def __init__(
        self,
        uri: str,
        params: HeliParams,
        *,
        signing_key: bytes | None = None,
        connect_timeout: float = 5.0,
        state_timeout: float = STATE_TIMEOUT_S,
        heartbeat_loss: float = HEARTBEAT_LOSS_S,
        system_id: int = HOST_SYSTEM_ID,
        component_id: int = HOST_COMPONENT_ID,
    ) -> None:
        self.uri = uri
        self.params = params
        self.period = params.control_period
        self.scale = full_scale(params.voltage_limits)
        self.signing_key = signing_key
        self.connect_timeout = connect_timeout
        self.state_timeout = state_timeout
        self.heartbeat_loss = heartbeat_loss
        self.system_id, self.component_id = system_id, component_id
        self.conn: MavConnection | None = None
        self.lockstep = False
        self.exact = False
        self.rig_id: tuple[int, int] | None = None
        self.armed = False
        self._reset_stream()

    def _reset_stream(self) -> None:
        self._last_rig_heartbeat = 0.0
        self._next_heartbeat = 0.0
        self._partial: dict[str, Any] = {}
        self._latest: StateSample | None = None
        self._returned_seq: int | None = None
        self._last_command: Any = None
        self._acks: list[Any] = []
        self._psi_prev = 0.0
        self._seen_hsq = False

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Connect and wait for the rig's HEARTBEAT; the motors stay unpowered.

        Raises
        ------
        LinkLost
            No HEARTBEAT from a rig within ``connect_timeout``.
        """
        if self.conn is None:
            self.conn = MavConnection(self.uri, system_id=self.system_id,
                                      component_id=self.component_id,
                                      signing_key=self.signing_key, link_id=2)
        self._reset_stream()
        self.armed = False
        t_end = time.monotonic() + self.connect_timeout
        while self.rig_id is None:
            self._heartbeat_due(force=True)
            self._pump(0.1)
            if self.rig_id is None and time.monotonic() > t_end:
                self._close_conn()
                raise LinkLost(f"no HEARTBEAT from a rig on {self.uri} within "
                               f"{self.connect_timeout:g} s")
        log.info("rig %d/%d on %s (%s%s)", *self.rig_id, self.uri,
                 "lockstep" if self.lockstep else "free-running",
                 ", exact state" if self.exact else "")

    def arm(self) -> None:
        """Arm with COMMAND_LONG 400 and wait for the first state sample.

        Raises
        ------
        RigError
            The rig denied arming (or never acknowledged it).
        """
        self._require_open()
        self._returned_seq = None
        self._latest = None  # the rig answers the ACK with a fresh sample
        self._command_arm(1.0)
        self.armed = True

    def read(self) -> StateSample:
        """The next state sample (lockstep: the step after the last write).

        Raises
        ------
        LinkLost
            Missed heartbeats, or the awaited sample did not arrive in ``state_timeout``.
        RigWatchdogTripped
            While armed, the rig reports its watchdog latched the outputs.
        """
        self._require_open()
        want = None if self._returned_seq is None else self._returned_seq + 1
        t0 = time.monotonic()
        next_resend = t0 + _RESEND_S
        while True:
            s = self._latest
            if s is not None and (want is None or s.seq >= want) and (
                    not self.lockstep or want is None or s.seq == want):
                break
            now = time.monotonic()
            if now - t0 > self.state_timeout:
                raise LinkLost(f"no state sample from the rig for {self.state_timeout:g} s "
                               f"(waiting for step {want})")
            if self.lockstep and self._last_command is not None and now > next_resend:
                self.conn.send(self._last_command)   # lost packet: the rig de-duplicates
                next_resend = now + _RESEND_S
            self._pump(min(0.01, self.state_timeout))
        self._returned_seq = s.seq
        if self.armed and s.flags.get("rig_watchdog"):
            raise RigWatchdogTripped("the rig's watchdog zeroed and latched its outputs")
        return s

    def write(self, u_d: np.ndarray) -> None:
        """Send ``u_d`` = [Vp, Vy] (V) for the step just read (HIL_ACTUATOR_CONTROLS).

        Raises
        ------
        NotArmed
            Before ``arm``.
        """
        self._require_open()
        if not self.armed:
            raise NotArmed("write() before arm(): nothing is sent")
        self._send_controls(np.asarray(u_d, dtype=float), armed=True)
        self._heartbeat_due()

    def disarm(self) -> None:
        """Send zero controls with the armed flag cleared, then disarm (COMMAND_LONG 400)."""
        was_armed, self.armed = self.armed, False
        if self.conn is None:
            return
        try:
            if not self.lockstep:  # in lockstep a command would step the twin once more
                self._send_controls(np.zeros(2), armed=False)
            if was_armed:  # one try: on a stop path a dead link must not delay us
                self._command_arm(0.0, tries=1)
        except RigError as exc:
            log.warning("disarm not acknowledged: %s", exc)
        self._last_command = None

    def close(self) -> None:
        """Disarm and release the link."""
        try:
            if self.conn is not None and self.armed:
                self.disarm()
        finally:
            self._close_conn()

    @property
    def link_stats(self) -> Any:
        """Counters of the connection (:class:`~twin.hal.mavlink_link.LinkStats`)."""
        return None if self.conn is None else self.conn.stats

    # ------------------------------------------------------------------ sending
    def _send_controls(self, u: np.ndarray, *, armed: bool) -> None:
        seq = self._returned_seq or 0
        controls = np.zeros(16)
        controls[:2] = np.clip(u / self.scale, -1.0, 1.0)
        flags = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if self.lockstep else 0
        if self.exact and np.all(np.abs(u) <= self.scale):
            controls[2:8] = split3(u).reshape(-1)
            flags |= FLAG_EXACT_VOLTS
        mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        msg = self.conn.mav.hil_actuator_controls_encode(
            step_to_usec(seq, self.period), controls.tolist(), mode, flags)
        self.conn.send(msg)
        self._last_command = msg if armed else None

    def _command_arm(self, value: float, tries: int = _ACK_TRIES) -> None:
        assert self.rig_id is not None
        cmd = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        for attempt in range(tries):
            self._acks.clear()
            self.conn.send(self.conn.mav.command_long_encode(
                self.rig_id[0], self.rig_id[1], cmd, attempt, value, 0, 0, 0, 0, 0, 0))
            t_end = time.monotonic() + _ACK_TIMEOUT_S
            while time.monotonic() < t_end:
                self._pump(0.02)
                for ack in self._acks:
                    if ack.command != cmd:
                        continue
                    if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                        return
                    raise RigError(f"rig refused {'arm' if value else 'disarm'}: "
                                   f"MAV_RESULT {ack.result}")
        raise RigError(f"no COMMAND_ACK to {'arm' if value else 'disarm'} after "
                       f"{tries} tries")

    def _heartbeat_due(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self.conn.send(self.conn.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink2.MAV_STATE_ACTIVE, 3))

    # ------------------------------------------------------------------ receiving
    def _pump(self, timeout: float) -> None:
        for msg, _addr in self.conn.poll(timeout):
            self._handle(msg)
        now = time.monotonic()
        if self.rig_id is not None and now - self._last_rig_heartbeat > self.heartbeat_loss:
            raise LinkLost(f"no HEARTBEAT from the rig for {self.heartbeat_loss:g} s")
        self._heartbeat_due()

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if msg.type == mavlink2.MAV_TYPE_GCS:
                return
            if self.rig_id is None:
                self.rig_id = src
            if src == self.rig_id:
                self._last_rig_heartbeat = time.monotonic()
                self.lockstep = bool(msg.custom_mode & CUSTOM_MODE_LOCKSTEP)
                self.exact = bool(msg.custom_mode & CUSTOM_MODE_EXACT)
            return
        if src != self.rig_id:
            return
        if kind == "COMMAND_ACK":
            if msg.target_system in (0, self.system_id):
                self._acks.append(msg)
                self._latest = None  # samples before the ACK predate the (dis)arm
                self._partial.clear()
        elif kind == "DEBUG_FLOAT_ARRAY":
            if msg.name == EXACT_STATE_NAME:
                self._partial["exact"] = msg
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            self._partial["aos"] = msg
        elif kind == "HIL_STATE_QUATERNION":
            self._seen_hsq = True
            self._complete(msg.time_usec, self._hsq_state(msg))
        elif kind == "ATTITUDE" and not self._seen_hsq and not self.lockstep:
            # fallback for rigs without HIL_STATE_QUATERNION (no step index: free-running)
            self._complete(int(msg.time_boot_ms) * 1000, self._attitude_state(msg))

    def _hsq_state(self, msg: Any) -> np.ndarray:
        pitch, yaw = quaternion_to_pitch_yaw(np.asarray(msg.attitude_quaternion))
        return self._from_ned(pitch, yaw, msg.pitchspeed, msg.yawspeed)

    def _attitude_state(self, msg: Any) -> np.ndarray:
        return self._from_ned(msg.pitch, msg.yaw, msg.pitchspeed, msg.yawspeed)

    def _from_ned(self, pitch: float, yaw: float, q: float, r: float) -> np.ndarray:
        psi = self._psi_prev + wrap_to_pi(-yaw - self._psi_prev)  # unwrap multi-turn yaw
        c = math.cos(pitch)
        dpsi = -r / c if abs(c) > 1e-6 else 0.0
        return np.array([pitch, psi, q, dpsi])

    def _complete(self, time_usec: int, state: np.ndarray) -> None:
        seq = usec_to_step(time_usec, self.period)
        t = time_usec * 1e-6
        tau = np.full(2, np.nan)
        true_state = None
        flags: dict[str, bool] = {}
        aos = self._partial.pop("aos", None)
        if aos is not None and aos.time_usec == time_usec:
            tau = np.asarray(aos.actuator[:2], dtype=float)
            flags["rig_armed"] = bool(aos.active & ACTIVE_ARMED)
            flags["rig_watchdog"] = bool(aos.active & ACTIVE_WATCHDOG)
        ex = self._partial.pop("exact", None)
        if ex is not None and ex.time_usec == time_usec:
            v = join3(np.asarray(ex.data[:3 * _N_EXACT], dtype=float).reshape(3, _N_EXACT))
            t, state, tau, true_state = float(v[0]), v[1:5], v[5:7], v[9:13]
        self._psi_prev = float(state[1])
        self._latest = StateSample(seq=seq, t=t, state=state, tau=tau,
                                   true_state=true_state, flags=flags)

    # ------------------------------------------------------------------ helpers
    def _require_open(self) -> None:
        if self.conn is None or self.rig_id is None:
            raise RigError("rig not open")

    def _close_conn(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.conn = None
        self.rig_id = None
        self.armed = False
