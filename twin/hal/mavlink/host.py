"""The host-side rig: a lab rig (or the served twin) behind the :class:`Rig` API.

The profile is in ``docs/mavlink.md`` and :mod:`twin.hal.mavlink.profile`. In short:

- host -> rig: ``HIL_ACTUATOR_CONTROLS`` (``controls[0..1]`` = V / full scale,
  ``controls[15]`` the session nonce, ``mode`` with ``MAV_MODE_FLAG_SAFETY_ARMED``,
  ``time_usec`` the step number), ``COMMAND_LONG`` 400 to arm/disarm (``param2`` the
  nonce; answered by ``COMMAND_ACK``), ``PARAM_REQUEST_LIST`` at open, ``TIMESYNC`` (real
  time) and ``HEARTBEAT`` at 1 Hz;
- rig -> host: one sample per step, ``HIL_STATE_QUATERNION`` and ``ACTUATOR_OUTPUT_STATUS``
  (applied volts, armed, watchdog and stop-cause bits), plus from the served twin the exact
  float64 supplement ``DEBUG_FLOAT_ARRAY`` ``H2D_X64``; ``PARAM_VALUE`` (its profile),
  ``STATUSTEXT`` (why it stopped), ``HEARTBEAT`` at 1 Hz.

The host pins its rig: after the first HEARTBEAT it accepts messages only from that
transport address and system/component id; anything else is counted and ignored. At open it
compares the rig's stated profile with its own parameters and refuses a mismatch, and it
refuses a real-time rate its link cannot carry.

Lockstep (announced by the rig's HEARTBEAT ``custom_mode``): ``write`` sends the command
for the step just read; ``read`` waits for the next step's sample and resends the command
(with backoff) until it arrives or ``link_timeout`` (2 s) passes. The rig answers a
repeated step from its cache, so loss each way costs time, never exactness.

Every stop the rig reports (disarm, e-stop, watchdog latch, envelope, lost owner) raises
:class:`~twin.hal.base.RigStopped` from ``read`` with the cause; "completed" runs have
every step armed.

The per-sample checks are :mod:`twin.hal.mavlink.sample_checks`'s, the profile's check at
open :mod:`twin.hal.mavlink.negotiation`'s (mixins on this class's state).
"""

from __future__ import annotations

import logging
import math
import secrets
import time
from array import array
from collections import deque
from typing import Any

import numpy as np

from twin.errors import NonFiniteCommand
from twin.hal.base import (
    LatencyExceeded,
    LinkLost,
    NotArmed,
    ProfileMismatch,
    RigBase,
    RigBusy,
    RigError,
    StateSample,
)
from twin.hal.mavlink.codec import (
    DEBUG_FLOAT_ARRAY,
    HIL_STATE_QUATERNION,
    WIRE_CLASS,
    WIRE_TYPES,
)
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.negotiation import ProfileCheck
from twin.hal.mavlink.profile import (
    ACK_TIMEOUT_S,
    ACTIVE_ARMED,
    ACTIVE_ROTOR_SPEED,
    ACTIVE_SENSOR_FAULT,
    ACTIVE_WATCHDOG,
    APPLIED_HISTORY,
    ARM_TRIES,
    CUSTOM_MODE_EXACT,
    CUSTOM_MODE_LOCKSTEP,
    CUSTOM_MODE_SLIM,
    DENY_IN_USE,
    DENY_REASONS,
    DISARMED_READ_S,
    EXACT_DOUBLES,
    EXACT_STATE_NAME,
    FLAG_EXACT_VOLTS,
    HEARTBEAT_LOSS_S,
    HEARTBEAT_PERIOD_S,
    HOST_COMPONENT_ID,
    HOST_SYSTEM_ID,
    LINK_TIMEOUT_S,
    LOCKSTEP_SPIN_S,
    OPEN_WAIT_S,
    PROFILE_PARAMS,
    RESEND_FIRST_S,
    RESEND_MAX_S,
    ROTOR_SPEED_SLOTS,
    SAMPLE_MESSAGES,
    SLIM_ACTIVE_SLOTS,
    SLIM_ROTOR_SLOTS,
    SLIM_STATE_NAME,
    STATE_REQUEST_PERIOD_S,
    STATE_TIMEOUT_S,
    STOP_CAUSES,
    STOP_MASK,
    STOP_SHIFT,
    TIMESYNC_PERIOD_S,
    full_scale,
    quaternion_to_pitch_yaw,
    split3_pair,
    usec_to_step,
    wrap_to_pi,
)
from twin.hal.mavlink.sample_checks import SampleChecks
from twin.hal.mavlink.signing import SigningState
from twin.plant.params import HeliParams
from twin.text import counted

__all__ = ["MavlinkRig", "LinkQuality"]

log = logging.getLogger(__name__)

_PARAM_RETRY_S = 0.5
_SAMPLE_KINDS = frozenset(SAMPLE_MESSAGES)
_REFUSED_GIVE_UP_S = 1.0  # open gives up this soon when the port refuses (ICMP)
_RTT_CAPACITY = 1 << 20
_DFA = WIRE_CLASS[DEBUG_FLOAT_ARRAY]
_F32, _F64 = np.float32, np.float64
_SLIM_LO, _SLIM_HI = SLIM_ACTIVE_SLOTS
_LOCKSTEP_FLAG = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
_ARMED_MODE = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
#: the sample flags by ``active`` word, kept for this many words (each sample gets a copy)
_FLAG_CACHE_MAX = 32


def printable(text: str) -> str:
    """``text`` from the rig (its ``STATUSTEXT``) as it may be shown: every character that
    is not printable (newlines, escape sequences, bells) written as its ``\\xNN`` (or
    ``\\uNNNN``) escape, so that a rig cannot break the one-line error, forge lines of the
    log or summary, or drive the user's terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


class LinkQuality:
    """Round trips, resends and losses seen by the host (all since the last arm)."""

    def __init__(self) -> None:
        self.rtt = np.zeros(_RTT_CAPACITY)
        self.n_rtt = 0
        self.commands = 0
        self.resends = 0
        self.samples = 0
        self.samples_missed = 0
        self.foreign = 0
        self.warned = False

    def add_rtt(self, seconds: float) -> None:
        """Record one round trip, s."""
        self.rtt[self.n_rtt % _RTT_CAPACITY] = seconds
        self.n_rtt += 1

    def summary(self) -> dict[str, Any]:
        """The ``link`` block of the summary JSON (ms for times)."""
        r = self.rtt[:min(self.n_rtt, _RTT_CAPACITY)]
        out: dict[str, Any] = {
            "rtt_samples": int(self.n_rtt), "commands": self.commands,
            "resends": self.resends, "samples": self.samples,
            "samples_missed": self.samples_missed, "foreign_ignored": self.foreign,
            "loss_fraction": (self.samples_missed / (self.samples + self.samples_missed)
                              if self.samples + self.samples_missed else 0.0),
            "resend_fraction": self.resends / self.commands if self.commands else 0.0,
        }
        if r.size:
            out.update(rtt_p50_ms=1e3 * float(np.percentile(r, 50)),
                       rtt_p99_ms=1e3 * float(np.percentile(r, 99)),
                       rtt_max_ms=1e3 * float(np.max(r)))
        return out


class MavlinkRig(SampleChecks, ProfileCheck, RigBase):
    """A MAVLink-speaking 2-DOF helicopter.

    Parameters
    ----------
    uri
        ``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT`` or a serial device.
    params
        Parameters of the physical rig: its control period, voltage limits (the full
        scale of the normalised controls) and pitch stops must match what the rig states.
    signing
        Signing key and state (:class:`~twin.hal.mavlink.signing.SigningState`), or the
        32-byte key itself.
    connect_timeout
        How long ``open`` waits for the rig's HEARTBEAT and profile, s.
    state_timeout
        Real time: how long ``read`` waits for a new sample before :class:`LinkLost`, s.
    link_timeout
        Lockstep: how long ``read`` resends a command without an answer, s.
    max_latency
        Real time: stop with :class:`LatencyExceeded` once a round trip exceeds this, s
        (None: only warn past half the control period).
    heartbeat_loss
        Link lost after this long without a rig HEARTBEAT, s.
    allow_remote
        Permit a listening host URI (``udpin:``) on a non-loopback address.
    system_id, component_id
        The host's MAVLink identity.
    slim
        Lockstep, against a rig that offers it (``CUSTOM_MODE_SLIM``): ask at each arm for
        the one-frame sample ``H2D_S64`` instead of the three messages (False: never ask;
        the host reads either form whatever it asked).

    Attributes
    ----------
    lockstep
        Whether the rig steps per command (from its HEARTBEAT).
    exact
        Whether the rig sends the exact float64 state supplement.
    rig_id
        (system, component) of the rig, learnt from its first HEARTBEAT.
    rig_addr
        Transport address of the rig (pinned at the first HEARTBEAT).
    profile
        What the rig stated (PARAM_VALUE id -> value).
    quality
        Link quality since the last arm (:class:`LinkQuality`).
    """

    def __init__(
        self,
        uri: str,
        params: HeliParams,
        *,
        signing: SigningState | bytes | None = None,
        connect_timeout: float = OPEN_WAIT_S,
        state_timeout: float = STATE_TIMEOUT_S,
        link_timeout: float = LINK_TIMEOUT_S,
        max_latency: float | None = None,
        heartbeat_loss: float = HEARTBEAT_LOSS_S,
        allow_remote: bool = False,
        system_id: int = HOST_SYSTEM_ID,
        component_id: int = HOST_COMPONENT_ID,
        slim: bool = True,
    ) -> None:
        self.uri = uri
        self.slim = bool(slim)
        #: the rig offers the one-frame sample (its HEARTBEAT's CUSTOM_MODE_SLIM)
        self.slim_capable = False
        self.params = params
        self.period = params.control_period
        self.scale = full_scale(params.voltage_limits)
        self._scale_pair = (float(self.scale[0]), float(self.scale[-1]))
        lim = params.voltage_limits   # the command's clamp: the full scale, then the limits
        self._applied_limits = (min(self._scale_pair[0], float(lim[0])),
                                min(self._scale_pair[1], float(lim[-1])))
        if isinstance(signing, bytes | bytearray):
            signing = SigningState(bytes(signing), 2)
        self.signing = signing
        self.connect_timeout = connect_timeout
        self.state_timeout = state_timeout
        self.link_timeout = link_timeout
        self.max_latency = max_latency
        self.heartbeat_loss = heartbeat_loss
        self.allow_remote = allow_remote
        self.system_id, self.component_id = system_id, component_id
        self.conn: MavConnection | None = None
        self.lockstep = False
        self.exact = False
        self.rig_id: tuple[int, int] | None = None
        self.rig_addr: Any = None
        self.armed = False
        self.profile: dict[str, float] = {}
        self.quality = LinkQuality()
        self.rig_text = ""
        self._nonce = 0
        self._nonce_f = 0.0
        self._flag_cache: dict[int, dict[str, bool]] = {}
        self._reset_stream()

    def _reset_stream(self) -> None:
        self._last_rig_heartbeat = 0.0
        self._next_heartbeat = 0.0
        self._next_timesync = 0.0
        self._parts: dict[str, Any] = {}
        self._latest: StateSample | None = None
        self._returned_seq: int | None = None
        self._last_command: Any = None
        self._command_sent_at = 0.0
        self._acks: list[Any] = []
        self._state_request_due = 0.0   # disarmed reads: when to ask the rig again
        self._psi_prev = 0.0
        self._confirmed = False
        # freshness: (t, step it was first seen), (state, step first seen), command span
        self._fresh_t: tuple[float, int] | None = None
        self._fresh_state: tuple[tuple[float, ...], int] | None = None
        self._span = [math.inf, -math.inf, math.inf, -math.inf]
        # applied-voltage check: the amplifier command the latest sample reports, the
        # commands the rig may be applying (newest last), and the mismatches in a row
        self._latest_amp = (0.0, 0.0, 0.0, 0.0)
        self._commanded: deque[tuple[float, float]] = deque([(0.0, 0.0)],
                                                            maxlen=APPLIED_HISTORY)
        self._mismatch = 0
        self._mismatch_log: list[tuple[tuple[float, float], tuple]] = []

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Connect, wait for the rig's HEARTBEAT and profile; the motors stay unpowered.

        Raises
        ------
        LinkLost
            No HEARTBEAT from a rig within ``connect_timeout``.
        ProfileMismatch
            The rig's full scale, period, limits or envelope differ from ``params``, it
            does not state them, or the link cannot carry the real-time stream.
        """
        if self.conn is None:
            self.conn = MavConnection(self.uri, system_id=self.system_id,
                                      component_id=self.component_id,
                                      signing=self.signing, allow_remote=self.allow_remote)
        self._reset_stream()
        self.armed = False
        self.rig_id = None
        self.rig_addr = None
        self.conn.priority = None
        self.profile = {}
        t_end = time.monotonic() + self.connect_timeout
        next_request = 0.0
        try:
            while self.rig_id is None or len(self.profile) < len(PROFILE_PARAMS):
                now = time.monotonic()
                refused = getattr(self.conn.transport, "refused", 0)
                if self.rig_id is None and refused >= 3 and now > t_end - (
                        self.connect_timeout - _REFUSED_GIVE_UP_S):
                    raise LinkLost(self._no_rig_message())  # nothing listens: say so soon
                if now > t_end:
                    if self.rig_id is None:
                        raise LinkLost(self._no_rig_message())
                    raise ProfileMismatch(
                        f"rig {self.uri} does not state its profile: no PARAM_VALUE "
                        f"{', '.join(p for p in PROFILE_PARAMS if p not in self.profile)} "
                        f"within {self.connect_timeout:g} s (docs/mavlink.md, Negotiation)")
                self._heartbeat_due(force=self.rig_id is None)
                if self.rig_id is not None and now >= next_request:
                    next_request = now + _PARAM_RETRY_S
                    self.conn.send(self.conn.mav.param_request_list_encode(*self.rig_id),
                                   self.rig_addr)
                self._pump(0.05)
            self._check_profile()
        except BaseException:
            self._close_conn()
            raise
        log.info("rig %d/%d on %s (%s%s)", *self.rig_id, self.uri,
                 "lockstep" if self.lockstep else "free-running",
                 ", exact state" if self.exact else "")

    def arm(self) -> None:
        """Arm with COMMAND_LONG 400 (a fresh session nonce) and wait for the ACK.

        Raises
        ------
        RigBusy
            Another host holds the rig.
        RigError
            The rig denied arming; :class:`LinkLost` if it never acknowledged.
        """
        self._require_open()
        self._returned_seq = None
        self._latest = None  # the rig answers the ACK with a fresh sample
        self._parts.clear()
        self._confirmed = False
        self._fresh_t = self._fresh_state = None
        self._commanded.clear()
        self._commanded.append((0.0, 0.0))   # before the first command the rig applies 0 V
        self._mismatch = 0
        self._mismatch_log.clear()
        self.quality = LinkQuality()
        self._nonce = 1 + secrets.randbelow((1 << 24) - 1)
        self._nonce_f = float(self._nonce)
        self._command_arm(1.0)
        self.armed = True

    def read(self) -> StateSample:
        """The next state sample (lockstep: the step after the last write).

        Raises
        ------
        LinkLost
            Missed heartbeats, or the awaited sample did not arrive (``state_timeout`` in
            real time, ``link_timeout`` of resending in lockstep).
        RigStopped
            While armed, the rig reports it stopped driving the motors (disarm, e-stop,
            envelope, lost owner); :class:`RigWatchdogTripped` for its watchdog latch.
        LatencyExceeded
            Real time: a round trip exceeded ``max_latency``.
        StaleState
            While armed, the samples kept coming but the state in them stopped updating
            (:data:`~twin.hal.mavlink.profile.FROZEN_TIME_S`, ``FROZEN_STATE_S``).
        """
        if self.conn is None or self.rig_id is None:
            self._require_open()   # raises
        if not self.armed:
            return self._read_disarmed()
        want = None if self._returned_seq is None else self._returned_seq + 1
        lockstep = self.lockstep and want is not None
        t0 = now = time.monotonic()
        limit = self.link_timeout if self.lockstep else self.state_timeout
        gap = RESEND_FIRST_S
        next_resend = t0 + gap
        while True:   # (armed throughout: only the checks below disarm)
            s = self._latest
            if s is not None:
                if want is None or (s.seq == want if lockstep else s.seq >= want):
                    if self._confirmed or s.flags["rig_armed"]:
                        break
                elif self._confirmed and not s.flags["rig_armed"]:
                    break  # the rig stopped: its report answers whatever step we wait for
            if now - t0 > limit:
                raise LinkLost(self._no_sample_message(want, limit))
            if self.lockstep and now >= next_resend:
                if self._last_command is not None:
                    self._resend_command()
                elif self.armed:  # the sample answering the arm was lost: ask again
                    self._send_arm(1.0, 0)
                gap = min(2.0 * gap, RESEND_MAX_S)
                next_resend = now + gap
            if self.lockstep:
                wait = next_resend - now
                now = self._pump(0.01 if wait > 0.01 else wait if wait > 0.0 else 0.0,
                                 LOCKSTEP_SPIN_S, True)
            else:
                now = self._pump(0.005)
        amp = self._latest_amp   # set with _latest: sample s's amplifier command and tau
        self._latest = None if lockstep else s
        if gap > RESEND_FIRST_S:  # this step's command had to be resent: log it per step
            s.flags["resent"] = True
        if self._returned_seq is not None and s.seq > self._returned_seq + 1:
            self.quality.samples_missed += s.seq - self._returned_seq - 1
        self._returned_seq = s.seq
        quality = self.quality
        quality.samples += 1
        if self._last_command is not None and lockstep:
            quality.add_rtt(now - self._command_sent_at)   # now: as the sample came in
        f = s.flags
        if not f["rig_armed"] or f["rig_watchdog"]:
            self._check_stopped(s)   # raises
        self._check_fresh(s)
        self._check_applied(s, amp)
        self._confirmed = True
        return s

    def _read_disarmed(self) -> StateSample:
        """:meth:`read` while disarmed (before the arm, after a stop): the rig streams no
        state then, so the host asks for it (``MAV_CMD_REQUEST_MESSAGE``,
        docs/mavlink.md). Lockstep: each read asks once and takes the answer (the rig does
        not step: the same state until the next arm). Real time: the next sample after the
        last one read (the rig streams to an asker for a while; the request is renewed
        every :data:`STATE_REQUEST_PERIOD_S`). A sample already here that is newer than
        the last one read (a stop's report) is taken first.

        Raises
        ------
        LinkLost
            No sample within :data:`DISARMED_READ_S`.
        RigBusy, RigError
            The rig refused the request (another host holds it; or it does not serve
            one).
        """
        want = None if self._returned_seq is None else self._returned_seq + 1
        s = self._latest
        t0 = now = time.monotonic()
        if not self.lockstep and now >= self._state_request_due:
            self._request_state(now)   # keeps the stream coming
        if s is None or not (want is None or s.seq >= want):
            if self.lockstep:
                s = self._latest = None   # the answer to this read's request, no other
                self._request_state(now)
            gap = RESEND_FIRST_S
            next_resend = now + gap
            while s is None or not (self.lockstep or want is None or s.seq >= want):
                if now - t0 > DISARMED_READ_S:
                    raise LinkLost(self._no_sample_message(want, DISARMED_READ_S)
                                   + " (disarmed: asked for it with MAV_CMD_REQUEST_MESSAGE)")
                if now >= next_resend:
                    self._request_state(now)
                    gap = min(2.0 * gap, RESEND_MAX_S)
                    next_resend = now + gap
                self._pump(max(0.0, min(next_resend - now, 0.005)))
                self._check_state_acks()
                s = self._latest
                now = time.monotonic()
        self._latest = None if self.lockstep else s
        self._returned_seq = s.seq
        return s

    def _request_state(self, now: float) -> None:
        self._state_request_due = now + STATE_REQUEST_PERIOD_S
        self.conn.send(self.conn.mav.command_long_encode(
            self.rig_id[0], self.rig_id[1], mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
            float(HIL_STATE_QUATERNION), 0, 0, 0, 0, 0, 0), self.rig_addr)

    def _check_state_acks(self) -> None:
        """Take the rig's answers to the state requests out of the ACKs; raise if it
        refused one."""
        cmd = mavlink2.MAV_CMD_REQUEST_MESSAGE
        acks = [a for a in self._acks if a.command == cmd]
        if not acks:
            return
        self._acks[:] = [a for a in self._acks if a.command != cmd]
        for ack in acks:
            if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                continue
            if ack.progress == DENY_IN_USE:
                raise RigBusy(f"rig {self.uri} is in use by another host (it refused the "
                              f"state request: {DENY_REASONS[DENY_IN_USE]})")
            raise RigError(f"rig {self.uri} does not send its state while disarmed: "
                           f"MAV_CMD_REQUEST_MESSAGE for HIL_STATE_QUATERNION answered "
                           f"MAV_RESULT {ack.result} (docs/mavlink.md, disarmed reads)"
                           f"{self._text_suffix()}")

    def write(self, u_d: np.ndarray) -> None:
        """Send ``u_d`` = [Vp, Vy] (V) for the step just read (HIL_ACTUATOR_CONTROLS).

        Raises
        ------
        NotArmed
            Before ``arm``.
        NonFiniteCommand
            ``u_d`` holds NaN or Inf: nothing is encoded or sent, whatever the layers above
            did (the wire's scaling ``max(-1, min(1, nan / S))`` would turn NaN into full
            scale).
        """
        if self.conn is None or self.rig_id is None:
            self._require_open()   # raises
        if not self.armed:
            raise NotArmed("write() before arm(): nothing is sent")
        u = np.asarray(u_d, dtype=float)
        v = u.tolist()   # Python floats in one call (not two numpy scalars)
        u0, u1 = v[0], v[1]
        if not 0.0 * u0 + 0.0 * u1 == 0.0:   # NaN for a NaN or an Inf, never an overflow
            raise NonFiniteCommand(f"rig {self.uri}: non-finite command u_d={[u0, u1]} not "
                                   "sent")
        self._send_controls(u0, u1, armed=True)
        self.last_sent = u
        span = self._span   # comparisons, not four min/max calls
        if u0 < span[0]:
            span[0] = u0
        if u0 > span[1]:
            span[1] = u0
        if u1 < span[2]:
            span[2] = u1
        if u1 > span[3]:
            span[3] = u1
        l0, l1 = self._applied_limits   # _expected_applied, within the limits a no-op
        self._commanded.append((u0, u1) if -l0 <= u0 <= l0 and -l1 <= u1 <= l1
                               else self._expected_applied(u0, u1))
        if not self.lockstep or self._command_sent_at >= self._next_heartbeat:
            self._heartbeat_due()   # (real time: and the TIMESYNC probes)

    def disarm(self) -> None:
        """Send zero controls with the armed flag cleared, then disarm (COMMAND_LONG 400)."""
        was_armed, self.armed = self.armed, False
        if self.conn is None:
            return
        try:
            if not self.lockstep and was_armed:  # in lockstep this would step once more
                self._send_controls(0.0, 0.0, armed=False)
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
        """Counters of the connection (:class:`~twin.hal.mavlink.link.LinkStats`)."""
        return None if self.conn is None else self.conn.stats

    def link_quality(self) -> dict[str, Any]:
        """Round trip (p50/p99/max, ms), loss, resends and ignored traffic since the arm."""
        out = self.quality.summary()
        out["mode"] = "lockstep" if self.lockstep else "real-time"
        if self._stats_snapshot is not None:
            out.update(self._stats_snapshot)
        return out

    _stats_snapshot: dict[str, Any] | None = None

    # ------------------------------------------------------------------ sending
    def _send_controls(self, u0: float, u1: float, *, armed: bool) -> None:
        """Frame and send the command [u0, u1] (V, finite) for the step just read: the
        normalised controls (clamped to [-1, 1]), the exact volts within the full scale,
        the nonce (one ``struct`` call, :meth:`~twin.hal.mavlink.codec.Framer.command`)."""
        seq = self._returned_seq or 0
        s0, s1 = self._scale_pair
        c0, c1 = u0 / s0, u1 / s1
        if not (-1.0 <= c0 <= 1.0 and -1.0 <= c1 <= 1.0):
            c0, c1 = max(-1.0, min(1.0, c0)), max(-1.0, min(1.0, c1))
        flags = _LOCKSTEP_FLAG if self.lockstep else 0
        if self.exact and -s0 <= u0 <= s0 and -s1 <= u1 <= s1:
            controls: tuple[float, ...] = (c0, c1, *split3_pair(u0, u1))
            flags |= FLAG_EXACT_VOLTS
        else:
            controls = (c0, c1)
        # time_usec: step_to_usec(seq, period) inlined (the same expression)
        command = (int(round(seq * self.period * 1e6)), flags, controls, self._nonce_f,
                   _ARMED_MODE if armed else 0)
        conn = self.conn
        conn.send_raw(conn.framer().command(*command), self.rig_addr)
        self.quality.commands += 1
        self._command_sent_at = time.monotonic()
        self._last_command = command if armed else None

    def _resend_command(self) -> None:
        # framed again: a fresh sequence number and signing timestamp (a repeated signed
        # frame would be dropped as a replay)
        conn = self.conn
        conn.send_raw(conn.framer().command(*self._last_command), self.rig_addr)
        self.quality.resends += 1

    def _send_arm(self, value: float, attempt: int) -> None:
        # param3 = 1: ask for the one-frame sample (a rig that does not offer it ignores it)
        slim = 1.0 if value and self.slim and self.slim_capable and self.lockstep else 0.0
        self.conn.send(self.conn.mav.command_long_encode(
            self.rig_id[0], self.rig_id[1], mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, attempt,
            value, float(self._nonce), slim, 0, 0, 0, 0), self.rig_addr)

    def _command_arm(self, value: float, tries: int = ARM_TRIES) -> None:
        assert self.rig_id is not None
        cmd = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
        what = "arm" if value else "disarm"
        for attempt in range(tries):
            self._acks.clear()
            self._send_arm(value, attempt)
            t_end = time.monotonic() + ACK_TIMEOUT_S
            while time.monotonic() < t_end:
                self._pump(0.01)
                for ack in self._acks:
                    if ack.command != cmd:
                        continue
                    if ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                        if ack.result_param2 != self._nonce and value:
                            continue  # an ACK of another session
                        return
                    if ack.progress == DENY_IN_USE:
                        raise RigBusy(f"rig {self.uri} is in use by another host "
                                      f"(it refused to {what}: "
                                      f"{DENY_REASONS[DENY_IN_USE]})")
                    raise RigError(f"rig {self.uri} refused to {what}: MAV_RESULT "
                                   f"{ack.result}{self._text_suffix()}")
        raise LinkLost(f"rig {self.uri}: no COMMAND_ACK to {what} after "
                       f"{counted(tries, 'try', 'tries')} of {ACK_TIMEOUT_S:g} s")

    def _heartbeat_due(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD_S
            self.conn.send(self.conn.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink2.MAV_STATE_ACTIVE, 3), self.rig_addr)
        if self.armed and not self.lockstep and now >= self._next_timesync:
            self._next_timesync = now + TIMESYNC_PERIOD_S
            self.conn.send(self.conn.mav.timesync_encode(0, time.monotonic_ns()),
                           self.rig_addr)

    # ------------------------------------------------------------------ receiving
    def _pump(self, timeout: float, spin: float = 0.0, first: bool = False) -> float:
        """Receive and handle what comes within ``timeout`` s; returns the clock after
        (``time.monotonic``, s)."""
        conn = self.conn
        for msg, addr in conn.poll(timeout, spin, first):
            self._handle(msg, addr)
        now = time.monotonic()
        if self.rig_id is not None and now - self._last_rig_heartbeat > self.heartbeat_loss:
            raise LinkLost(f"rig {self.uri}: no HEARTBEAT for {self.heartbeat_loss:g} s")
        if now >= self._next_heartbeat:
            self._heartbeat_due()
        return now

    def _handle(self, msg: Any, addr: Any) -> None:
        if type(msg) is _DFA and msg.name == SLIM_STATE_NAME and msg.src_ids == self.rig_id \
                and addr == self.rig_addr:   # the one-frame sample of the pinned rig
            self._complete_slim(msg)
            return
        kind = msg.get_type()
        src = msg.src_ids if type(msg) in WIRE_TYPES else (msg.get_srcSystem(),
                                                           msg.get_srcComponent())
        if self.rig_id is None:
            if kind == "HEARTBEAT" and msg.type != mavlink2.MAV_TYPE_GCS:
                self.rig_id, self.rig_addr = src, addr
                self.conn.priority = addr   # the pinned rig keeps the link through a flood
                self._last_rig_heartbeat = time.monotonic()
                self.lockstep = bool(msg.custom_mode & CUSTOM_MODE_LOCKSTEP)
                self.exact = bool(msg.custom_mode & CUSTOM_MODE_EXACT)
                self.slim_capable = bool(msg.custom_mode & CUSTOM_MODE_SLIM)
            return
        if src != self.rig_id or addr != self.rig_addr:
            self.quality.foreign += 1   # the rig is pinned: nobody else may speak for it
            return
        if kind in _SAMPLE_KINDS:
            if kind == "DEBUG_FLOAT_ARRAY" and msg.name != EXACT_STATE_NAME:
                if msg.name == SLIM_STATE_NAME:   # the one-frame sample: the whole of it
                    self._complete_slim(msg)
                return
            parts = self._parts
            parts[kind] = msg
            # a sample completes once every part is here (its three kinds, or two without
            # the exact supplement): before, completing cannot succeed
            if len(parts) >= (3 if self.exact else 2):
                self._try_complete(msg.time_usec)
        elif kind == "HEARTBEAT":
            self._last_rig_heartbeat = time.monotonic()
            self.lockstep = bool(msg.custom_mode & CUSTOM_MODE_LOCKSTEP)
            self.exact = bool(msg.custom_mode & CUSTOM_MODE_EXACT)
            self.slim_capable = bool(msg.custom_mode & CUSTOM_MODE_SLIM)
        elif kind == "COMMAND_ACK":
            if msg.target_system in (0, self.system_id) and len(self._acks) < 16:
                self._acks.append(msg)
        elif kind == "TIMESYNC":
            if msg.tc1 != 0 and self.armed:
                rtt = (time.monotonic_ns() - msg.ts1) * 1e-9
                if 0.0 <= rtt < 60.0:
                    self._on_rtt(rtt)
        elif kind == "PARAM_VALUE":
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            pid = pid.rstrip("\x00")
            if pid in PROFILE_PARAMS:
                self.profile[pid] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.rig_text = printable(text.rstrip("\x00"))
            log.warning("rig %s says: %s", self.uri, self.rig_text)

    def _try_complete(self, time_usec: int) -> None:
        parts = self._parts
        hsq = parts.get("HIL_STATE_QUATERNION")
        aos = parts.get("ACTUATOR_OUTPUT_STATUS")
        if hsq is None or aos is None or hsq.time_usec != time_usec \
                or aos.time_usec != time_usec:
            return
        ex = parts.get("DEBUG_FLOAT_ARRAY")
        if self.exact and (ex is None or ex.time_usec != time_usec):
            return
        parts.clear()
        self._complete(time_usec, hsq, aos, ex if self.exact else None)

    def _flags(self, active: int) -> dict[str, bool]:
        """The sample's flags from the rig's ``active`` word: a new dict (the layers above
        add to it), copied from the one kept for that word (a run sees two or three)."""
        kept = self._flag_cache.get(active)
        if kept is not None:
            return kept.copy()
        flags = self._flags_of(active)
        if len(self._flag_cache) < _FLAG_CACHE_MAX:
            self._flag_cache[active] = flags
        return flags.copy()

    @staticmethod
    def _flags_of(active: int) -> dict[str, bool]:
        """The sample's flags from the rig's ``active`` word."""
        flags = {"rig_armed": bool(active & ACTIVE_ARMED),
                 "rig_watchdog": bool(active & ACTIVE_WATCHDOG)}
        code = (active >> STOP_SHIFT) & STOP_MASK
        if code:
            flags[f"rig_stop_{STOP_CAUSES.get(code, 'unknown')}"] = True
        if active & ACTIVE_SENSOR_FAULT:   # kept by the rig for the rest of the session
            flags["rig_sensor_fault"] = True
        return flags

    def _complete(self, time_usec: int, hsq: Any, aos: Any, ex: Any) -> None:
        # every step: scalar Python, one array for the exact state's parts (views of it)
        active = int(aos.active)
        rotors = (np.array([aos.actuator[i] for i in ROTOR_SPEED_SLOTS], dtype=float)
                  if active & ACTIVE_ROTOR_SPEED else None)
        if ex is not None:
            self._complete_exact(time_usec, ex.data, active, rotors)
            return
        t = time_usec * 1e-6
        pitch, yaw = quaternion_to_pitch_yaw(np.asarray(hsq.attitude_quaternion))
        state = self._from_ned(pitch, yaw, hsq.pitchspeed, hsq.yawspeed)
        tau = np.array(aos.actuator[:2], dtype=float)
        psi = float(state[1])
        if math.isfinite(psi):
            self._psi_prev = psi
        self._latest = StateSample(usec_to_step(time_usec, self.period), t, state, tau,
                                   None, self._flags(active), rotors)
        act = aos.actuator
        self._latest_amp = (float(act[2]), float(act[3]), float(act[0]), float(act[1]))

    def _complete_exact(self, time_usec: int, d: Any, active: int,
                        rotors: np.ndarray | None) -> None:
        """The sample from the exact supplement's floats ``d`` (``H2D_X64``, or the
        one-frame ``H2D_S64``'s first 39): [hi(13), mid(13), lo(13)] joined as
        (hi + mid) + lo in double arithmetic, the sign of a zero from hi: five numpy calls
        on the decoded float32 array (half the CPU of joining 13 Python floats and building
        the array from them)."""
        n = EXACT_DOUBLES
        x = (np.frombuffer(d, _F32, 3 * n) if type(d) is array
             else np.asarray(d[:3 * n], dtype=_F32)).astype(_F64)
        hi = x[:n]
        v = hi + x[n:2 * n]
        v += x[2 * n:3 * n]
        np.copysign(v, hi, out=v)
        j = v.tolist()   # the arrays are views of v; the scalars Python's floats
        psi = j[2]
        if psi - psi == 0.0:   # finite
            self._psi_prev = psi
        # the step: usec_to_step(time_usec, period) inlined (the same expression)
        self._latest = StateSample(int(round(time_usec / (self.period * 1e6))), j[0],
                                   v[1:5], v[5:7], v[9:13], self._flags(active), rotors)
        self._latest_amp = (j[7], j[8], j[5], j[6])   # amplifier command, tau

    def _complete_slim(self, msg: Any) -> None:
        """The one-frame sample ``H2D_S64`` (docs/mavlink.md): the exact state, the
        ``active`` word from its two 16-bit halves, the rotor speeds. A malformed word
        (not two integers below 2^16) is counted as bad data and the frame ignored."""
        d = msg.data
        lo, hi = d[_SLIM_LO], d[_SLIM_HI]
        if not (0.0 <= lo < 65536.0 and 0.0 <= hi < 65536.0):   # False for a NaN too
            self.conn.stats.bad_data += 1
            return
        a_lo, a_hi = int(lo), int(hi)
        if a_lo != lo or a_hi != hi:   # not integers
            self.conn.stats.bad_data += 1
            return
        active = a_lo | (a_hi << 16)
        rotors = (np.array([d[i] for i in SLIM_ROTOR_SLOTS], dtype=float)
                  if active & ACTIVE_ROTOR_SPEED else None)
        self._complete_exact(msg.time_usec, d, active, rotors)

    def _from_ned(self, pitch: float, yaw: float, q: float, r: float) -> np.ndarray:
        psi = self._psi_prev + wrap_to_pi(-yaw - self._psi_prev)  # unwrap multi-turn yaw
        c = math.cos(pitch)
        dpsi = -r / c if abs(c) > 1e-6 else 0.0
        return np.array([pitch, psi, q, dpsi])

    def _on_rtt(self, rtt: float) -> None:
        q = self.quality
        q.add_rtt(rtt)
        if rtt > 0.5 * self.period and not q.warned:
            q.warned = True
            log.warning("rig %s: round trip %.2f ms exceeds half the control period "
                        "(%.2f ms): the loop runs on stale state", self.uri, 1e3 * rtt,
                        0.5e3 * self.period)
        if self.max_latency is not None and rtt > self.max_latency:
            raise LatencyExceeded(f"rig {self.uri}: round trip {1e3 * rtt:.2f} ms exceeds "
                                  f"--max-latency-ms {1e3 * self.max_latency:g}")

    # ------------------------------------------------------------------ messages
    def _no_rig_message(self) -> str:
        refused = getattr(self.conn.transport, "refused", 0) if self.conn else 0
        why = " (the port refused our datagrams: nothing listens there)" if refused else ""
        return (f"no HEARTBEAT from a rig on {self.uri}{why}; is `heli2dof rig` (or the lab "
                "rig) running there?")

    def _no_sample_message(self, want: int | None, limit: float) -> str:
        parts = sorted(self._parts)
        missing = ""
        if "HIL_STATE_QUATERNION" in parts:
            need = {"ACTUATOR_OUTPUT_STATUS"} | ({"DEBUG_FLOAT_ARRAY"} if self.exact else set())
            lack = sorted(need - set(parts))
            if lack:
                missing = (f"; HIL_STATE_QUATERNION arrives without {' and '.join(lack)}"
                           " (required, docs/mavlink.md)")
        how = (f"resending for {limit:g} s (--link-timeout)" if self.lockstep
               else f"{limit:g} s")
        return (f"rig {self.uri}: no state sample for step {want} after {how}{missing}")

    def _text_suffix(self) -> str:
        return f" (rig says: {self.rig_text})" if self.rig_text else ""

    def _require_open(self) -> None:
        if self.conn is None or self.rig_id is None:
            raise RigError(f"rig {self.uri} is not open")

    def _close_conn(self) -> None:
        if self.conn is not None:
            st = self.conn.stats
            self._stats_snapshot = {"rejected_signature": st.rejected_signature,
                                    "bad_data": st.bad_data, "rate_limited": st.rate_limited}
            self.conn.close()
        self.conn = None
        self.rig_id = None
        self.armed = False
