"""The twin served as a MAVLink rig (``heli2dof rig --listen ...``): :class:`RigServer`
acts on each message (sessions, commands, the profile), steps the twin and sends its
samples. Its two stepping modes are :mod:`twin.hal.mavlink.stepping`'s:

- **lockstep** (PX4-SITL style): the twin steps exactly one control period for each
  ``HIL_ACTUATOR_CONTROLS`` whose step number (``time_usec``) equals the twin's. The answer
  (one datagram of ``DEBUG_FLOAT_ARRAY`` ``H2D_X64``, ``ACTUATOR_OUTPUT_STATUS`` and
  ``HIL_STATE_QUATERNION``) is kept, and a repeated command for the step just done is
  answered from it: each step runs exactly once, however often the host resends. Time
  stands still between commands, so lockstep needs no wall-clock watchdog; each arm from
  disarmed starts an episode at step 0 from the initial state.
- **free-running**: the twin steps at the preset's control rate on the wall clock (coarse
  sleep, then a short spin to the deadline) and applies the latest command; the period
  jitter and overruns are measured (:meth:`ServerStats.timing`). The rig's watchdog zeroes
  the motor voltages when the owner's last actuator message is older than ``watchdog_s``
  (50 ms) and latches them at zero until a re-arm.

**Sessions** (:mod:`twin.hal.mavlink.session`). An arm opens a session owned by the arming
endpoint: its transport address (UDP address and port, or TCP connection), its MAVLink
system/component ids, its signing link id when signed, and the session nonce it sent.
While a session is open, anyone else's arm, disarm or actuator message is refused
(``COMMAND_ACK`` DENIED with reason ``DENY_IN_USE`` and a ``STATUSTEXT``) and counted, and
the owner's run is untouched. The session ends on disarm, on the owner's heartbeat loss
and on the owner's TCP close. When the rig stops driving the motors on its own (e-stop,
watchdog, envelope, lost owner, twin failure) it says why in
``ACTUATOR_OUTPUT_STATUS.active`` and in a ``STATUSTEXT``.

**Faults** (:mod:`twin.hal.mavlink.faults`) can be injected for HIL tests of the host:
the link's as a decorator of the transport, the operator's and the sensor's here.

Its ideas live in mixins, one module each: sessions in
:mod:`twin.hal.mavlink.rig_sessions`, HEARTBEAT, ATTITUDE and the peer table in
:mod:`twin.hal.mavlink.beacons`, the stated profile in :mod:`twin.hal.mavlink.negotiation`,
the sensor faults in :mod:`twin.hal.mavlink.faults`; stepping in
:mod:`twin.hal.mavlink.stepping`. What stays here: the state, the per-step path (command,
step, sample) and housekeeping.

It binds to loopback unless ``allow_remote`` is set. Peers that send a valid (and, with a
key, correctly signed) message get its HEARTBEAT (1 Hz) and ``ATTITUDE`` (50 Hz); only the
session owner gets the state stream. While no session is open, a host may ask for the state
(``MAV_CMD_REQUEST_MESSAGE`` for ``HIL_STATE_QUATERNION``): it gets one sample at once
(lockstep: the twin does not step), and in real time every period's for
:data:`~twin.hal.mavlink.profile.STATE_WATCH_S` after each request (a bring-up reads the
encoders at rest before it arms).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twin.errors import TwinError
from twin.hal.base import RigError
from twin.hal.mavlink.beacons import MAX_PEERS, Beacons
from twin.hal.mavlink.bounded import BoundedTable, EventLog
from twin.hal.mavlink.codec import HIL_ACTUATOR_CONTROLS, WIRE_CLASS, WIRE_TYPES
from twin.hal.mavlink.faults import (
    LINK_FAULTS,
    Fault,
    FaultyTransport,
    SensorFaultInjection,
)
from twin.hal.mavlink.link import MavConnection, mavlink2
from twin.hal.mavlink.negotiation import ProfileStatement
from twin.hal.mavlink.profile import (
    ACTIVE_ARMED,
    ACTIVE_ROTOR_SPEED,
    ACTIVE_SENSOR_FAULT,
    ACTIVE_WATCHDOG,
    EXACT_STATE_ARRAY_ID,
    EXACT_STATE_NAME,
    FLAG_EXACT_VOLTS,
    HEARTBEAT_LOSS_S,
    LOCKSTEP_OWNER_LOSS_S,
    NONCE_CONTROL,
    RIG_COMPONENT_ID,
    RIG_SYSTEM_ID,
    RIG_WATCHDOG_S,
    SLIM_STATE_NAME,
    STOP_CAUSES,
    STOP_SHIFT,
    euler_to_quaternion,
    full_scale,
    split3_bytes,
    step_to_usec,
    wrap_to_pi,
)
from twin.hal.mavlink.rig_sessions import SessionKeeping
from twin.hal.mavlink.session import Session
from twin.hal.mavlink.signing import SigningState
from twin.hal.mavlink.stepping import CycleTimes, FreeRunning, Lockstep
from twin.hal.mavlink.transports import Address
from twin.hal.safety import Envelope
from twin.hal.watchdog import CommandWatchdog
from twin.plant.params import HeliParams, resolve_params
from twin.plant.twin import Twin

if TYPE_CHECKING:
    from twin.hal.rig_plant import RigPlant

__all__ = ["RigServer", "ServerStats", "MAX_EVENTS_KEPT"]

log = logging.getLogger(__name__)

_MAX_REASONS = 64
#: events of each kind the stats keep (the newest; sessions opened, stops, watchdog trips,
#: faults fired): anyone may arm an idle unsigned rig and disarm it again, as often as the
#: frame budgets let them
MAX_EVENTS_KEPT = 1024
_EXACT_NAME = EXACT_STATE_NAME.encode()
_SLIM_NAME = SLIM_STATE_NAME.encode()
#: the one-frame sample's tail after the 39 exact floats: active's halves (and rotors)
_SLIM_ACTIVE = struct.Struct("<2f")
_SLIM_ACTIVE_ROTORS = struct.Struct("<4f")
_STOP_CODES = {name: code for code, name in STOP_CAUSES.items()}
_HAC = WIRE_CLASS[HIL_ACTUATOR_CONTROLS]
#: a served rig that could not be reopened is tried again (at an arm) at most this often, s
PLANT_RETRY_S = 5.0
#: an actuator message's sender is noted in the peer table at most this often, s
_NOTE_PEER_S = 0.1


def _check_period(name: str, value: float) -> None:
    """Refuse a timing argument of :class:`RigServer` that is not a finite number > 0, s.

    Raises
    ------
    RigError
        ``value`` is NaN, infinite, zero, negative or not a number.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RigError(f"RigServer {name} must be a number of seconds, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise RigError(f"RigServer {name} must be a finite number of seconds > 0, got {v!r}"
                       + (" (a NaN watchdog never trips)" if math.isnan(v) else ""))


@dataclass
class ServerStats:
    """What the served twin did (counters, refusals, watchdog events, loop timing)."""

    steps: int = 0
    answered_from_cache: int = 0
    ignored: dict[str, int] = field(default_factory=dict)   #: reason -> count
    refused: dict[str, int] = field(default_factory=dict)   #: refusals of non-owners
    clamped: int = 0
    #: each log below keeps the newest :data:`MAX_EVENTS_KEPT` and counts the rest
    #: (``dropped``): the rig's own clock at each watchdog trip and the command's age then
    watchdog_trips: EventLog = field(default_factory=lambda: EventLog(MAX_EVENTS_KEPT))
    #: cause, run time, and the rig's clock at the stop (``wall_s``: ``perf_counter`` s)
    stops: EventLog = field(default_factory=lambda: EventLog(MAX_EVENTS_KEPT))
    #: the rig's clock (``perf_counter`` s) at each session opened (an accepted new arm):
    #: with the stops' ``wall_s``, a hand-over's time
    armed_wall_s: EventLog = field(default_factory=lambda: EventLog(MAX_EVENTS_KEPT))
    #: injected faults that fired (each at most once a session)
    faults: EventLog = field(default_factory=lambda: EventLog(MAX_EVENTS_KEPT))
    #: actuator messages of the session owner with its nonce (however many others flood)
    owner_commands: int = 0
    #: free-running: each cycle's start, and the overruns
    cycles: CycleTimes = field(default_factory=lambda: CycleTimes(0.0, 1))

    def count(self, reason: str) -> None:
        """Count one ignored message under ``reason``."""
        if reason in self.ignored or len(self.ignored) < _MAX_REASONS:
            self.ignored[reason] = self.ignored.get(reason, 0) + 1

    def refuse(self, reason: str) -> None:
        """Count one refused message of a non-owner under ``reason``."""
        if reason in self.refused or len(self.refused) < _MAX_REASONS:
            self.refused[reason] = self.refused.get(reason, 0) + 1

    def dropped(self) -> dict[str, int]:
        """How many of each event log's oldest entries were let go (its cap reached)."""
        return {"watchdog_trips": self.watchdog_trips.dropped, "stops": self.stops.dropped,
                "armed_wall_s": self.armed_wall_s.dropped, "faults": self.faults.dropped}

    @property
    def overruns(self) -> int:
        """Free-running cycles whose work ended after the next one was due."""
        return self.cycles.overruns

    def timing(self) -> dict[str, float]:
        """Free-running loop jitter (:func:`~twin.hal.mavlink.stepping.timing_summary`) of
        the recorded cycles."""
        return self.cycles.summary()


class RigServer(SessionKeeping, Beacons, SensorFaultInjection, ProfileStatement):
    """Serve a :class:`~twin.plant.twin.Twin` over MAVLink 2 following ``docs/mavlink.md``.

    Parameters
    ----------
    listen
        ``udpin:HOST:PORT`` (bind and answer whoever talks to it), ``tcp:HOST:PORT`` or
        ``tcpin:HOST:PORT`` (listen for TCP hosts), ``udpout:HOST:PORT`` (talk to a host
        that listens) or a serial device.
    params
        Preset name, TOML path or parameters of the served plant.
    lockstep
        Step once per actuator message instead of in real time.
    signing_key
        32-byte MAVLink 2 signing key; unsigned, wrongly signed and replayed packets are
        then dropped before anything else.
    signing_state_file
        Where the signing timestamps persist across restarts (see
        :class:`~twin.hal.mavlink.signing.SigningState`); None keeps them in memory.
    backlash
        Model the gear slack.
    initial_state
        [theta, psi, theta_dot, psi_dot] at start, rad and rad/s (default level, at rest).
    watchdog_s
        Free-running rig watchdog: zero and latch the outputs this long after the owner's
        last command, s.
    allow_remote
        Permit binding to a non-loopback address.
    exact
        Send the float64 state supplement (``H2D_X64``) for bit-exact lockstep.
    faults
        Faults to inject (:func:`~twin.hal.mavlink.faults.parse_fault`).
    seed
        Seed of the fault generator (datagram loss).
    lock
        ``"yaw"`` or ``"pitch"``: serve the twin with that axis clamped (``Twin(lock=)``).
    rt_priority
        Free-running: run the watchdog thread at this ``SCHED_FIFO`` priority where the OS
        allows it (:class:`~twin.hal.watchdog.CommandWatchdog`).
    owner_loss_s
        End the session after this long without a message from its owner, s (default
        :data:`~twin.hal.mavlink.profile.HEARTBEAT_LOSS_S` in real time,
        ``LOCKSTEP_OWNER_LOSS_S`` in lockstep).
    slim
        Lockstep with ``exact``: advertise the one-frame sample (``H2D_S64``,
        ``CUSTOM_MODE_SLIM``) and send it to an owner that asked for it at its arm (False:
        the three messages to every host).
    plant
        A HAL rig to serve instead of the twin (:class:`~twin.hal.rig_plant.RigPlant`);
        ``params``, ``backlash`` and ``lock`` then do not apply.

    Raises
    ------
    RigError
        On a non-loopback bind without ``allow_remote``, or a ``watchdog_s`` or
        ``owner_loss_s`` that is not a finite number > 0 (a NaN watchdog would never trip:
        every comparison with NaN is False), before any socket is opened.
    """

    def __init__(
        self,
        listen: str,
        params: str | HeliParams = "paper",
        *,
        lockstep: bool = False,
        signing_key: bytes | None = None,
        signing_state_file: str | Path | None = None,
        backlash: bool = True,
        initial_state: np.ndarray | None = None,
        watchdog_s: float = RIG_WATCHDOG_S,
        allow_remote: bool = False,
        exact: bool = True,
        faults: list[Fault] | None = None,
        seed: int = 0,
        system_id: int = RIG_SYSTEM_ID,
        component_id: int = RIG_COMPONENT_ID,
        lock: str | None = None,
        owner_loss_s: float | None = None,
        plant: RigPlant | None = None,
        rt_priority: int | None = None,
        slim: bool = True,
    ) -> None:
        _check_period("watchdog_s", watchdog_s)
        if owner_loss_s is not None:
            _check_period("owner_loss_s", owner_loss_s)
        # plant: a HAL rig served in place of the twin (``rig --plant URI``); its own
        # parameters then describe the served plant
        self.params = resolve_params(params) if plant is None else plant.params
        self.twin = Twin(self.params, backlash=backlash, lock=lock) if plant is None else plant
        self._served_rig = plant is not None
        self.period = self.twin.control_period
        self.lockstep = bool(lockstep)
        self.exact = bool(exact)
        #: the one-frame sample is offered (lockstep, exact)
        self.slim_capable = self.lockstep and self.exact and bool(slim)
        self.watchdog_s = float(watchdog_s)
        self.owner_loss_s = float(
            (LOCKSTEP_OWNER_LOSS_S if self.lockstep else HEARTBEAT_LOSS_S)
            if owner_loss_s is None else owner_loss_s)
        self.initial_state = (np.zeros(4) if initial_state is None
                              else np.asarray(initial_state, dtype=float))
        if plant is None:
            # the twin's first step costs about 0.5 s here (1 s and more on a loaded
            # machine: its compiled kernels load): taken now, before the rig announces
            # itself, not in the first period a host's arm or command waits on
            self.twin.step(np.zeros(2))
        self.twin.reset(*self.initial_state)
        self.limits = self.params.voltage_limits
        self.scale = full_scale(self.limits)
        self._scale = (float(self.scale[0]), float(self.scale[-1]))
        self._limits = (float(self.limits[0]), float(self.limits[-1]))
        self.envelope = Envelope.for_params(self.params)
        self.system_id, self.component_id = system_id, component_id
        if listen.startswith("tcp:"):
            listen = "tcpin:" + listen[len("tcp:"):]  # a rig serves TCP
        signing = None if signing_key is None else SigningState(
            signing_key, 1, None if signing_state_file is None else Path(signing_state_file))
        self.conn = MavConnection(listen, system_id=system_id, component_id=component_id,
                                  signing=signing, allow_remote=allow_remote)
        self.stats = ServerStats(cycles=CycleTimes(self.period))
        #: free-running: the watchdog on its own thread (lockstep needs none)
        self.watchdog = None if self.lockstep else CommandWatchdog(
            self.watchdog_s, self.period, self._watchdog_latch, rt_priority=rt_priority)
        self.faults = list(faults or [])
        #: the link faults (drop, delay) as a decorator of the transport, or None
        self.link_faults: FaultyTransport | None = None
        if any(f.kind in LINK_FAULTS for f in self.faults):
            self.link_faults = FaultyTransport(
                self.conn.transport, self.faults, seed=seed, on_fired=self._fired,
                run_time=lambda now: self.run_time(now) if self.armed else None)
            self.conn.transport = self.link_faults
        self.armed = False
        self.watchdog_latched = False
        self.session: Session | None = None
        self.stop_cause = "none"
        self.command = np.zeros(2)      #: latest valid command, V (before arming logic)
        self.applied = np.zeros(2)      #: motor voltages applied during the last period, V
        self.last_command_wall: float | None = None
        self._armed_wall = 0.0
        self._owner_heartbeat = 0.0
        self._former: tuple[Address, float] | None = None
        #: the last sample sent: (step, time_usec, quaternion, body rates, active bits,
        #: actuator values, H2D_X64 (name, id, bytes) or None), answered again to a resent
        #: command of the step before
        self._answer: tuple[int, int, tuple, tuple, int, list, tuple | None] | None = None
        #: Twin.sample (a served HAL rig has none: its properties one by one)
        self._twin_sample = getattr(self.twin, "sample", None)
        self._peers: BoundedTable = BoundedTable(MAX_PEERS)
        #: the actuator sender last noted in the peer table, and until when that holds
        self._noted: tuple[Address, float] = (None, 0.0)
        #: the twin's sample taken by _step just after it stepped (the answer's), or None
        self._fresh: tuple | None = None
        #: disarmed hosts that asked for the state: address -> until (perf_counter s)
        self._watchers: BoundedTable = BoundedTable(MAX_PEERS)
        self._refusal_text: BoundedTable = BoundedTable(MAX_PEERS)
        self._frozen: tuple[float, np.ndarray] | None = None  #: (t, measured) held by freeze
        #: a sensor fault happened in this session: every later sample says so
        #: (ACTIVE_SENSOR_FAULT), so a host that missed the faulty sample still sees it
        self.sensor_fault = False
        self._next_heartbeat = 0.0
        self._next_attitude = 0.0
        self._next_expiry = 0.0
        #: why the served rig is down (it failed and could not be reopened), or None
        self.plant_down: str | None = None
        self._plant_retry_at = 0.0
        self.ready = threading.Event()

    # ------------------------------------------------------------------ public
    def serve(self, stop: threading.Event | None = None, duration: float | None = None
              ) -> ServerStats:
        """Serve until ``stop`` is set or ``duration`` (s of wall time) has passed.

        Returns
        -------
        ServerStats
            Counters, refusals, watchdog trips and (free-running) loop timing.
        """
        stop = stop or threading.Event()
        t_end = math.inf if duration is None else time.perf_counter() + duration
        log.info("serving the %s twin on %s (%s, signing %s)", self.params.name,
                 self.conn.uri, "lockstep" if self.lockstep else
                 f"free-running at {1.0 / self.period:g} Hz", "on" if self.conn.signed
                 else "off")
        self.ready.set()
        if self.watchdog is not None:
            self.watchdog.start()
        try:
            mode = (Lockstep(self) if self.lockstep
                    else FreeRunning(self, self.stats.cycles))
            mode.run(stop, t_end)
        finally:
            if self.watchdog is not None:
                self.watchdog.stop()
            if self.session is not None:  # the owner hears of it at once, not by timeout
                self._end_session("shutdown", time.perf_counter())
            self.armed = False
            self.applied = np.zeros(2)
        if not self.lockstep:
            log.info("free-running timing: %s", self.stats.timing())
        return self.stats

    def close(self) -> None:
        """Zero the outputs, save the signing state and release the socket."""
        self.armed = False
        self.applied = np.zeros(2)
        if self._served_rig:
            self.twin.close()
        self.conn.close()

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the server's socket is bound to."""
        return self.conn.local_address

    @property
    def outputs_live(self) -> bool:
        """True while commands reach the motors (armed and the watchdog not latched)."""
        return self.armed and not self.watchdog_latched

    def run_time(self, now: float) -> float:
        """Run seconds of the fault schedule: simulated time in lockstep, wall-clock time
        since the arm in real time."""
        return self.twin.time if self.lockstep else now - self._armed_wall

    def report(self) -> dict[str, Any]:
        """Counters for ``rig --stats`` and tests."""
        st = self.stats
        out = {"steps": st.steps, "answered_from_cache": st.answered_from_cache,
               "ignored": dict(st.ignored), "refused": dict(st.refused),
               "clamped": st.clamped, "owner_commands": st.owner_commands,
               "watchdog_trips": [{"command_age_s": w["command_age_s"],
                                   "due_age_s": w["due_age_s"]} for w in st.watchdog_trips],
               "stops": list(st.stops), "armed_wall_s": list(st.armed_wall_s),
               "faults": list(st.faults), "events_dropped": st.dropped(),
               **self.conn.stats.as_dict()}
        if not self.lockstep:
            out["timing"] = st.timing()
            out["watchdog_thread"] = self.watchdog.rt_status
        return out

    # ------------------------------------------------------------------ serving
    # what the stepping modes (:mod:`twin.hal.mavlink.stepping`) drive
    def handle(self, msgs: list[tuple[Any, Address]], now: float) -> None:
        """Act on the messages of one poll (received at ``now``)."""
        if getattr(self.conn.transport, "closed", None):   # a stream transport's closes
            self._on_closed(now)   # before the others' messages: a new host's arm may be one
        for msg, addr in msgs:
            self._handle(msg, addr, now)

    def run_cycle(self) -> None:
        """Free-running: step one period on the latest command (zero unless the outputs
        are live) and send the sample."""
        self._step(self.command if self.outputs_live else np.zeros(2))
        self._send_state()

    def next_held_datagram(self) -> float | None:
        """Clock time at which a datagram held by an injected delay is due, or None."""
        return None if self.link_faults is None else self.link_faults.next_due

    def _handle(self, msg: Any, addr: Address, now: float) -> None:
        if type(msg) is _HAC:   # the per-step command: no name look-up
            # its sender is noted in the peer table at most every _NOTE_PEER_S (the peer
            # expiry is seconds): not a table write a step
            if addr != self._noted[0] or now >= self._noted[1]:
                self._note_peer(addr, now)
                self._noted = (addr, now + _NOTE_PEER_S)
            self._on_actuators(msg, addr, msg.src_ids, msg.signing_link_id, now)
            return
        kind = msg.get_type()
        src = msg.src_ids if type(msg) in WIRE_TYPES else (msg.get_srcSystem(),
                                                           msg.get_srcComponent())
        link_id = getattr(msg, "signing_link_id", None)
        self._note_peer(addr, now)
        s = self.session
        if kind == "HIL_ACTUATOR_CONTROLS":
            self._on_actuators(msg, addr, src, link_id, now)
        elif kind == "HEARTBEAT":
            if s is not None and s.owns(addr, src, link_id):
                self._owner_heartbeat = now
        elif kind == "COMMAND_LONG":
            self._on_command(msg, addr, src, link_id, now)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer at once, so the host measures the trip
                self._emit(self.conn.pack([self.conn.mav.timesync_encode(
                    time.monotonic_ns(), msg.ts1)]), addr)
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ"):
            self._send_profile(msg, addr)
        else:
            self.stats.count("unhandled message")

    def _on_actuators(self, msg: Any, addr: Address, src: tuple[int, int],
                      link_id: int | None, now: float) -> None:
        s = self.session
        if s is None:
            self.stats.count("actuators while disarmed")
            f = self._former
            if f is not None and f[0] == addr:
                self._send_state()  # the former owner learns of the stop from the reply
            return
        if not (addr == s.addr and src == s.src and link_id == s.link_id):   # s.owns()
            self._refuse("actuators from another host", None, src, addr, now)
            return
        if msg.controls[NONCE_CONTROL] != s.nonce:
            self.stats.count("actuators with another session's nonce")
            return
        self._owner_heartbeat = now  # any message of the owner shows it is alive
        self.stats.owner_commands += 1
        lockstep = self.lockstep
        # the step: usec_to_step(time_usec, period) inlined (the same expression)
        k = int(round(msg.time_usec / (self.period * 1e6))) if lockstep else 0
        if lockstep and k != self.twin.steps:
            a = self._answer
            if a is not None and k + 1 == a[0]:
                # a resend: the host missed our answer; answer again, never step twice
                self.stats.answered_from_cache += 1
                self._emit(self._frame_answer(), s.addr)
            else:
                self.stats.count("stale step number")
            return
        volts = self._decode_volts(msg)
        if isinstance(volts, str):  # refused outright: never scaled or clamped into range
            self.stats.count(volts)
            log.error("refused the owner's command (%s): outputs zeroed, session ended", volts)
            self._end_session("bad-command", now)
            return
        self.last_command_wall = now
        if self.watchdog is not None and not self.watchdog_latched:
            self.watchdog.feed(now)
        if not msg.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED or self.watchdog_latched:
            volts = np.zeros(2)
        self.command = volts
        if lockstep:
            self._step(volts)
            self._send_state()

    def _decode_volts(self, msg: Any) -> np.ndarray | str:
        """The volts [Vp, Vy] of the owner's command, or why it is refused outright: a
        non-finite value, or ``controls[0..1]`` outside the profile's [-1, 1]."""
        # scalar Python: this runs once per step, where numpy's per-call cost dominates;
        # the controls are Python floats (the codec's struct unpacks them)
        c = msg.controls
        c0, c1 = c[0], c[1]
        if not (-1.0 <= c0 <= 1.0 and -1.0 <= c1 <= 1.0):   # False for a NaN too
            if not (math.isfinite(c0) and math.isfinite(c1)):
                return "non-finite controls"
            return "controls beyond full scale"
        s0, s1 = self._scale
        v0, v1 = c0 * s0, c1 * s1
        if msg.flags & FLAG_EXACT_VOLTS:
            e0 = (c[2] + c[4]) + c[6]   # join3 of the pair
            e1 = (c[3] + c[5]) + c[7]
            # the supplement must agree with the standard field (else it is garbage; a NaN
            # or Inf never agrees), and it is clamped to the same full scale
            d0, d1 = 1e-6 * s0, 1e-6 * s1   # |e - v| <= 1e-6 S, in comparisons
            if -d0 <= e0 - v0 <= d0 and -d1 <= e1 - v1 <= d1:
                if -s0 <= e0 <= s0 and -s1 <= e1 <= s1:
                    v0, v1 = e0, e1
                else:
                    v0, v1 = min(s0, max(-s0, e0)), min(s1, max(-s1, e1))
                    self.stats.clamped += 1
            elif not (math.isfinite(e0) and math.isfinite(e1)):
                return "non-finite exact volts"
            else:
                self.stats.count("inconsistent exact volts")
        l0, l1 = self._limits
        if -l0 <= v0 <= l0 and -l1 <= v1 <= l1:
            return np.array((v0, v1))
        return np.array((min(l0, max(-l0, v0)), min(l1, max(-l1, v1))))

    def reset_plant(self, now: float) -> bool:
        """Reset the twin (or reopen a served rig) to the initial state; False if a served
        rig cannot be reopened (its link or board is gone): the rig then keeps serving
        with :attr:`plant_down` saying why, refuses arms, and tries again at an arm at most
        every :data:`PLANT_RETRY_S` (a reopen may wait seconds for a rig that is gone)."""
        if self.plant_down is not None and now < self._plant_retry_at:
            return False
        try:
            self.twin.reset(*self.initial_state)
        except (RigError, TwinError, OSError) as exc:
            if self.plant_down is None:
                log.error("the served rig cannot be reopened (%s): arms are refused until "
                          "it can", exc)
            self.plant_down = f"{type(exc).__name__}: {exc}"
            self._plant_retry_at = now + PLANT_RETRY_S
            return False
        if self.plant_down is not None:
            log.info("the served rig reopened")
        self.plant_down = None
        return True

    # ------------------------------------------------------------------ state out
    def _step(self, volts: np.ndarray) -> None:
        self._fresh = None
        self.applied = np.asarray(volts, dtype=float)
        if self.plant_down is not None:   # a served rig that failed and did not reopen
            return
        try:
            self.twin.step(self.applied)
        except TwinError as exc:
            log.error("twin failed (%s); resetting it disarmed", exc)
            self._end_session("twin-failure", time.perf_counter())
            self.reset_plant(time.perf_counter())
            return
        self.stats.steps += 1
        sample = self._twin_sample
        if sample is not None:   # one sample a step: the envelope's and the answer's
            fresh = self._fresh = sample()
            measured = fresh[3]
        else:
            measured = self.twin.measured
        if self.armed:
            if self.envelope.violation(measured) is not None:
                self._end_session("envelope", time.perf_counter())

    def _send_state(self, to: Address | None = None) -> bool:
        """Send the current sample to ``to`` (default: the owner, or the former owner
        shortly after a stop, and the disarmed hosts that asked for it); True if it was
        sent (it is then kept as :attr:`_answer` for a resent command of the same step).
        An owner that asked for the one-frame sample gets ``H2D_S64``, anyone else the
        three messages."""
        watchers: list[Address] = []
        if to is None:
            s = self.session   # (self._state_target(): the owner's, while one is)
            to = s.addr if s is not None else self._state_target()
            if self._watchers:
                watchers = self._live_watchers(to)
            if to is None and not watchers:
                self._fresh = None   # (taken for this answer only)
                return False
        s = self.session
        if s is not None and s.slim and to == s.addr and not watchers:
            self._slim_answer()
        else:
            self._full_answer()
        data = self._frame_answer()
        if to is not None:
            self._emit(data, to)
        for addr in watchers:
            self._emit(data, addr)
        return True

    def _sample_values(self) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray,
                                      np.ndarray | None, int]:
        """(steps, t, true state, measured state (sensor faults applied), tau, rotor
        speeds or None, the ``active`` word) of the sample to send now."""
        sample, fresh = self._twin_sample, self._fresh
        self._fresh = None
        if fresh is not None:   # the sample _step took just after it stepped
            steps, t_meas, true, meas, tau, rotors = fresh
        elif sample is not None:   # Twin.sample(): the arrays in one call
            steps, t_meas, true, meas, tau, rotors = sample()
        else:
            tw = self.twin
            steps, t_meas, true, meas, tau = tw.steps, tw.time, tw.state, tw.measured, tw.tau
            rotors = tw.measured_rotor_speed
        if self.faults and self.armed:
            t_meas, meas = self._sensor_faults(t_meas, meas, time.perf_counter())
        armed, latched = self.armed, self.watchdog_latched
        active = ((ACTIVE_ARMED if armed else 0)
                  | (ACTIVE_WATCHDOG if latched else 0)
                  | (0b11 if armed and not latched else 0)
                  | (ACTIVE_SENSOR_FAULT if self.sensor_fault else 0)
                  | (_STOP_CODES[self.stop_cause] << STOP_SHIFT)
                  | (0 if rotors is None else ACTIVE_ROTOR_SPEED))
        return steps, t_meas, true, meas, tau, rotors, active

    def _slim_answer(self) -> None:
        """:attr:`_answer` as the one-frame sample ``H2D_S64`` (docs/mavlink.md): the
        exact state's 39 floats, the ``active`` word in two 16-bit halves, the rotor
        speeds."""
        steps, t_meas, true, meas, tau, rotors, active = self._sample_values()
        data = split3_bytes([t_meas, *meas.tolist(), *tau.tolist(), *self.applied.tolist(),
                             *true.tolist()])
        if rotors is None:
            data += _SLIM_ACTIVE.pack(active & 0xFFFF, active >> 16)
        else:
            data += _SLIM_ACTIVE_ROTORS.pack(active & 0xFFFF, active >> 16, *rotors.tolist())
        # time_usec: step_to_usec(steps, period) inlined (the same expression)
        self._answer = (steps, int(round(steps * self.period * 1e6)), None, None, active,
                        None, data)

    def _full_answer(self) -> None:
        """:attr:`_answer` as the three messages (``H2D_X64`` if exact,
        ``ACTUATOR_OUTPUT_STATUS``, ``HIL_STATE_QUATERNION``)."""
        steps, t_meas, true, meas, tau, rotors, active = self._sample_values()
        theta, psi, dtheta, dpsi = meas.tolist()
        tau0, tau1 = tau.tolist()
        a0, a1 = self.applied.tolist()
        yaw_rate_ned = -dpsi
        q = euler_to_quaternion(theta, wrap_to_pi(-psi)) if math.isfinite(theta + psi) \
            else (math.nan,) * 4
        rates = (-yaw_rate_ned * math.sin(theta), dtheta, yaw_rate_ned * math.cos(theta))
        if rotors is None:
            actuator = [tau0, tau1, a0, a1]
        else:   # the profile's optional rotor speeds (tachometers)
            actuator = [tau0, tau1, a0, a1, *rotors.tolist()]
        exact = None
        if self.exact:
            exact = (_EXACT_NAME, EXACT_STATE_ARRAY_ID, split3_bytes(
                [t_meas, theta, psi, dtheta, dpsi, tau0, tau1, a0, a1, *true.tolist()]))
        self._answer = (steps, step_to_usec(steps, self.period), q, rates, active, actuator,
                        exact)

    def _frame_answer(self) -> bytes:
        """The datagram of :attr:`_answer` (framed again each time: a fresh sequence number
        and signing timestamp, so that a resent answer is not dropped as a replay)."""
        _, usec, q, rates, active, actuator, exact = self._answer
        if q is None:   # the one-frame sample
            return self.conn.framer().slim_sample(usec, _SLIM_NAME, exact)
        return self.conn.framer().sample(usec, q, rates, active, actuator, exact)

    def _emit(self, data: bytes, to: Address) -> None:
        """Send one datagram (through the injected link faults, the transport's)."""
        self.conn.send_raw(data, to)

    def _ack(self, command: int, result: int, dest: tuple[int, int], addr: Address,
             nonce: int = 0, progress: int = 0) -> None:
        self._emit(self.conn.pack([self.conn.mav.command_ack_encode(
            command, result, progress, nonce, dest[0], dest[1])]), addr)

    def _status(self, severity: int, text: str, addr: Address) -> None:
        self._emit(self.conn.pack([self.conn.mav.statustext_encode(
            severity, f"heli2dof rig: {text}".encode()[:50])]), addr)

    # ------------------------------------------------------------------ housekeeping
    def housekeeping(self, now: float) -> None:
        """Between polls: held datagrams due, e-stop faults, the watchdog's trip report,
        the owner's liveness, peer expiry, HEARTBEAT and ATTITUDE."""
        if self.link_faults is not None:
            self.link_faults.flush(now)
        if self.armed:
            if self.faults:
                t = self.run_time(now)
                for f in self.faults:
                    if f.kind == "estop" and not f.fired and t >= f.at_s:
                        self._fired(f)
                        self._end_session("estop", now)
            wd = self.watchdog
            if wd is not None:
                last = self.last_command_wall
                # the coming period must not run on a command older than the limit; the
                # watchdog thread trips on its own, this is the serving loop's backstop
                if (not self.watchdog_latched and last is not None
                        and now - last + self.period > self.watchdog_s):
                    wd.trip(now, last)
                trip = wd.take_trip()
                if trip is not None:
                    self._report_watchdog_trip(*trip)
            if self.armed and now - self._owner_heartbeat > self.owner_loss_s:
                log.warning("no message from the owner for %.2f s", now - self._owner_heartbeat)
                self._end_session("owner-lost", now)
        self._beacons(now)

    def _watchdog_latch(self, age: float) -> None:
        """The trip itself (on the watchdog thread): flags and zero outputs only."""
        self.watchdog_latched = True
        self.command = np.zeros(2)
        self.applied = np.zeros(2)
        self.stop_cause = "watchdog"

    def _report_watchdog_trip(self, when: float, age: float) -> None:
        """Log, count and tell the owner of a trip (on the serving loop)."""
        # the age the rule trips at (what a test checks; how late it came is a timing)
        due = self.watchdog.lead if self.watchdog is not None else self.watchdog_s - self.period
        self.stats.watchdog_trips.append({"wall_s": when, "command_age_s": age,
                                          "due_age_s": due})
        self.stats.stops.append({"cause": "watchdog", "run_time_s": self.run_time(when),
                                 "wall_s": when})
        log.warning("rig watchdog: no actuator message for %.1f ms; outputs zeroed and "
                    "latched until re-arm", 1e3 * age)
        if self.session is not None:
            self._status(mavlink2.MAV_SEVERITY_CRITICAL, "watchdog: outputs latched at zero",
                         self.session.addr)

