"""The heli2dof MAVLink profile: constants and the pure (numpy-only) encodings.

Both ends of the link (:mod:`twin.hal.mavlink`, the host; :mod:`twin.hal.mavlink.server`, the
served twin) take every number of the profile from here, so a constant has one home.
``docs/mavlink.md`` is the human-readable form for lab firmware authors.

Angles: MAVLink attitude is NED (yaw positive clockwise seen from above); the twin's yaw
psi is positive counter-clockwise (z up). So MAVLink ``pitch = theta`` and
``yaw = -psi``; body rates of a roll-free pitch/yaw gimbal are
``p = -psi_ned_dot sin(theta)``, ``q = theta_dot``, ``r = psi_ned_dot cos(theta)``.

Exact lockstep: MAVLink floats are float32, so a double ``d`` is split into three float32
parts ``hi = f32(d)``, ``mid = f32(d - hi)``, ``lo = f32(d - hi - mid)``. For every finite
double with ``1e-30 < |d| < 3e38`` the sum ``hi + mid + lo`` in double arithmetic is ``d``
bit for bit (24 + 24 + 24 mantissa bits cover the 53 of a double). The served twin sends its
state this way (``DEBUG_FLOAT_ARRAY`` named ``H2D_X64``) and the host sends its voltages this
way (``HIL_ACTUATOR_CONTROLS.controls[2..7]``), so lockstep through MAVLink reproduces the
in-process twin exactly. Lab rigs may omit both supplements.
"""

from __future__ import annotations

import math
import struct
import sys
from array import array
from math import isfinite
from operator import sub

import numpy as np

_F32_PAIR = struct.Struct("<2f")
_F32N: dict[int, struct.Struct] = {}   # "<nf" for each length n split

__all__ = [
    "RIG_SYSTEM_ID", "RIG_COMPONENT_ID", "HOST_SYSTEM_ID", "HOST_COMPONENT_ID",
    "UNLIMITED_FULL_SCALE_V", "HEARTBEAT_PERIOD_S", "HEARTBEAT_LOSS_S", "STATE_TIMEOUT_S",
    "RIG_WATCHDOG_S", "CUSTOM_MODE_LOCKSTEP", "CUSTOM_MODE_EXACT", "CUSTOM_MODE_WATCHDOG",
    "ACTIVE_WATCHDOG", "ACTIVE_ARMED", "ACTIVE_SENSOR_FAULT", "FLAG_EXACT_VOLTS",
    "ACTIVE_ROTOR_SPEED", "ROTOR_SPEED_SLOTS",
    "EXACT_STATE_NAME",
    "EXACT_STATE_ARRAY_ID", "EXACT_DOUBLES", "full_scale", "split3", "join3", "step_to_usec",
    "usec_to_step",
    "euler_to_quaternion", "quaternion_to_pitch_yaw", "wrap_to_pi", "LINK_TIMEOUT_S",
    "RESEND_FIRST_S", "RESEND_MAX_S", "LOCKSTEP_SPIN_S", "LOCKSTEP_SPIN_POLICY",
    "SPIN_POLICIES", "OPEN_WAIT_S", "ACK_TIMEOUT_S",
    "ARM_TRIES", "split3_pair", "split3_bytes", "STOP_SHIFT", "STOP_MASK", "STOP_CAUSES",
    "stop_code", "DENY_IN_USE", "DENY_REASONS",
    "NONCE_CONTROL", "PROFILE_PARAMS", "PROFILE_VERSION", "TIMESYNC_PERIOD_S",
    "SAMPLE_MESSAGES", "link_capacity_bps", "LOCKSTEP_OWNER_LOSS_S", "FROZEN_TIME_S",
    "FROZEN_STATE_S", "FROZEN_COMMAND_SPAN_V", "APPLIED_TOLERANCE_V", "APPLIED_TOLERANCE_REL",
    "APPLIED_MISMATCH_STEPS", "APPLIED_HISTORY", "STATE_WATCH_S", "STATE_REQUEST_PERIOD_S",
    "DISARMED_READ_S", "CUSTOM_MODE_SLIM", "SLIM_STATE_NAME", "SLIM_ACTIVE_SLOTS",
    "SLIM_ROTOR_SLOTS", "SLIM_FLOATS",
]

#: The rig (served twin or lab firmware): system 1, MAV_COMP_ID_AUTOPILOT1.
RIG_SYSTEM_ID = 1
RIG_COMPONENT_ID = 1
#: The host (controller PC): system 255, MAV_COMP_ID_MISSIONPLANNER, like a ground station.
HOST_SYSTEM_ID = 255
HOST_COMPONENT_ID = 190

#: Full scale of ``controls[0..1]`` on a channel with no voltage limit, V. A power of two,
#: so that ``V / full_scale`` and back are exact; the paper's peak of ~141 V fits.
UNLIMITED_FULL_SCALE_V = 256.0

#: HEARTBEAT period, both ways, s.
HEARTBEAT_PERIOD_S = 1.0
#: The link is lost after this long without a HEARTBEAT (3.5 missed beats), s.
HEARTBEAT_LOSS_S = 3.5
#: A lockstep rig ends the session after this long without a message from its owner, s:
#: nothing moves between commands, so it waits out a stalled (not dead) host longer.
LOCKSTEP_OWNER_LOSS_S = 10.0
#: ... or after this long without the state sample a read waits for, s.
STATE_TIMEOUT_S = 0.5
#: A real-time rig zeroes and latches its outputs this long after the owner's last actuator
#: message, s (lockstep has no wall-clock watchdog: nothing moves between commands).
RIG_WATCHDOG_S = 0.05

#: Lockstep: the host resends its command until the answer arrives, for at most this long,
#: then the link is lost (``--link-timeout``), s. Lockstep has no physical hazard (the twin
#: does not move between commands), so this bounds a stuck run, not a motor.
LINK_TIMEOUT_S = 2.0
#: Lockstep: first resend after this long without the answer, s; each further resend
#: waits twice as long, up to ``RESEND_MAX_S``.
RESEND_FIRST_S = 0.01
RESEND_MAX_S = 0.1
#: Lockstep: while a run steps, each side reads its socket without sleeping for up to this
#: long before it sleeps in ``select``, s: the answer comes within tens of microseconds,
#: and a sleep and wake-up of the process costs as much again (more on an idle machine).
#: Adaptive: a side whose spins keep missing (a loaded machine) sleeps instead.
LOCKSTEP_SPIN_S = 0.0003
#: The lockstep wait's policy, both sides (the one line to change after measuring it idle
#: and with two busy loops: ``python tools/mavlink_check.py speed --spin adaptive --spin
#: always --spin never [--load]``; docs/mavlink.md, Lockstep speed):
#:
#: - ``"adaptive"``: spin up to :data:`LOCKSTEP_SPIN_S`, judged by its hits, and not at all
#:   for a while once the machine has more runnable tasks than the side has cores (a
#:   contended CPU: another task waits for the core the spinner holds; where the OS does
#:   not count them, once the side was preempted);
#: - ``"always"``: spin judged by its hits only (on a loaded machine too);
#: - ``"never"``: wait in ``poll`` only (a sleep and a wake-up every step).
LOCKSTEP_SPIN_POLICY = "adaptive"
#: The values :data:`LOCKSTEP_SPIN_POLICY` may take.
SPIN_POLICIES = ("adaptive", "always", "never")
#: The host stops with ``StaleState`` once the sample time (the exact supplement's ``t``)
#: has stood still this long while the step numbers advanced, s of steps.
FROZEN_TIME_S = 0.1
#: ... or, from a rig without the supplement (no time of its own), once the measured state
#: (angles and rates) stayed bit for bit the same this long while the commands sent moved
#: by more than ``FROZEN_COMMAND_SPAN_V`` (V): a rig driven that hard moves by more than
#: an encoder count in that time (a rig at rest under a steady command is not flagged).
FROZEN_STATE_S = 0.25
FROZEN_COMMAND_SPAN_V = 2.0
#: The host checks what the rig reports applied (``ACTUATOR_OUTPUT_STATUS.actuator[2..3]``,
#: the amplifier command after the rig's clamp) against what it commanded: a channel agrees
#: within ``APPLIED_TOLERANCE_V + APPLIED_TOLERANCE_REL * |commanded|`` (V); disagreement on
#: ``APPLIED_MISMATCH_STEPS`` samples in a row stops the run (a rig at another full scale
#: than it states). In real time the rig may apply any of the host's last
#: ``APPLIED_HISTORY`` commands (the link's latency).
APPLIED_TOLERANCE_V = 0.05
APPLIED_TOLERANCE_REL = 0.01
APPLIED_MISMATCH_STEPS = 10
APPLIED_HISTORY = 32
#: How long ``open`` waits for the rig's HEARTBEAT and profile, s.
OPEN_WAIT_S = 5.0
#: Arm/disarm: wait this long for the COMMAND_ACK, s, and try this many times.
ACK_TIMEOUT_S = 0.5
ARM_TRIES = 5
#: Free-running: the host sends TIMESYNC this often to measure the round trip, s.
TIMESYNC_PERIOD_S = 0.1
#: A disarmed host reads the state by asking for it: ``COMMAND_LONG``
#: ``MAV_CMD_REQUEST_MESSAGE`` (512) with ``param1`` = 115 (``HIL_STATE_QUATERNION``). The
#: rig answers ``COMMAND_ACK`` and one whole sample of its current state (lockstep: without
#: stepping); a real-time rig then also sends that host every period's sample for this
#: long, s (each request renews it; an arm ends it: while a session is open only its
#: owner gets the stream, and anyone else's request is refused).
STATE_WATCH_S = 1.0
#: A disarmed host reading a real-time rig renews its request this often, s.
STATE_REQUEST_PERIOD_S = 0.25
#: A disarmed read gives up (``LinkLost``) after this long without a sample, s.
DISARMED_READ_S = 0.5

#: ACTUATOR_OUTPUT_STATUS.active bits 24..27: why the rig stopped driving the motors
#: (kept until the next arm; 0 while it is armed and live).
STOP_SHIFT = 24
STOP_MASK = 0xF
STOP_CAUSES = {0: "none", 1: "disarm", 2: "estop", 3: "watchdog", 4: "envelope",
               5: "owner-lost", 6: "twin-failure", 7: "shutdown", 8: "bad-command"}

#: COMMAND_ACK.progress (MAVLink's "reason" for a DENIED result) when the rig is armed by
#: another host. The rig also sends a STATUSTEXT saying so.
DENY_IN_USE = 1
DENY_REASONS = {DENY_IN_USE: "in use by another host"}

#: The session nonce: the host puts a random integer in [1, 2**24) in the arm COMMAND_LONG
#: ``param2``; the rig echoes it in COMMAND_ACK ``result_param2`` and accepts actuator
#: messages only with ``controls[NONCE_CONTROL]`` equal to it (exact in float32).
NONCE_CONTROL = 15

#: PARAM_VALUE ids the rig states on PARAM_REQUEST_LIST (float32 values); the host
#: compares them with its own parameters at open and refuses a mismatch.
PROFILE_PARAMS = ("H2D_PROFILE", "H2D_PERIOD", "H2D_FS_P", "H2D_FS_Y", "H2D_VLIM_P",
                  "H2D_VLIM_Y", "H2D_PITCH_MIN", "H2D_PITCH_MAX")
PROFILE_VERSION = 1

#: The messages of one state sample, rig -> host, in the order sent (one datagram).
SAMPLE_MESSAGES = ("DEBUG_FLOAT_ARRAY", "ACTUATOR_OUTPUT_STATUS", "HIL_STATE_QUATERNION")

#: HEARTBEAT.custom_mode bits of the rig.
CUSTOM_MODE_LOCKSTEP = 1 << 0   #: steps once per actuator message
CUSTOM_MODE_EXACT = 1 << 1      #: sends the H2D_X64 exact-state supplement
CUSTOM_MODE_WATCHDOG = 1 << 2   #: outputs latched at zero by the rig watchdog
#: answers a lockstep host that asks for it (arm ``param3`` = 1) with the one-frame sample
#: ``H2D_S64`` instead of the three messages (optional; needs the exact supplement)
CUSTOM_MODE_SLIM = 1 << 3

#: ACTUATOR_OUTPUT_STATUS.active bits beyond the per-channel bits 0 (pitch) and 1 (yaw).
#: A sensor fault (injected or detected) happened during this session; kept until the next
#: arm, so that a host that missed the faulty sample still learns of it.
ACTIVE_SENSOR_FAULT = 1 << 29
#: The rig measures its rotor speeds (tachometers): ``actuator[4..5]`` hold the main and
#: tail rotor speeds, rad/s (float32), an optional field of the profile.
ACTIVE_ROTOR_SPEED = 1 << 28
#: ACTUATOR_OUTPUT_STATUS.actuator slots of the rotor speeds [main, tail].
ROTOR_SPEED_SLOTS = (4, 5)
ACTIVE_WATCHDOG = 1 << 30
ACTIVE_ARMED = 1 << 31

#: HIL_ACTUATOR_CONTROLS.flags bit (profile extension): controls[2..7] carry the exact volts.
#: Bit 0 is MAVLink's HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP.
FLAG_EXACT_VOLTS = 1 << 32

#: DEBUG_FLOAT_ARRAY name and array_id of the exact-state supplement (layout version 1):
#: 3 x [t, theta, psi, theta_dot, psi_dot, tau_p, tau_y, u_p, u_y, x_true(4)] split hi/mid/lo.
EXACT_STATE_NAME = "H2D_X64"
#: Doubles in the ``H2D_X64`` supplement (each as three float32 parts): t, the measured
#: state (4), the applied voltages (2), the amplifier command (2), the true state (4).
EXACT_DOUBLES = 13
EXACT_STATE_ARRAY_ID = 1
#: DEBUG_FLOAT_ARRAY name of the one-frame sample (optional, lockstep, asked for by the
#: host's arm ``param3`` = 1 where the rig's HEARTBEAT has :data:`CUSTOM_MODE_SLIM`):
#: ``data[0..38]`` the ``H2D_X64`` layout, ``data[39..40]`` the ``ACTUATOR_OUTPUT_STATUS``
#: ``active`` word as its low and high 16 bits (integers, exact in float32),
#: ``data[41..42]`` the rotor speeds [main, tail] (rad/s) when ``active`` bit 28 is set.
#: It carries everything the host reads from the three messages, in one frame.
SLIM_STATE_NAME = "H2D_S64"
SLIM_ACTIVE_SLOTS = (39, 40)
SLIM_ROTOR_SLOTS = (41, 42)
#: floats of the one-frame sample's data (rotor speeds included)
SLIM_FLOATS = 43


def stop_code(cause: str) -> int:
    """The ``STOP_CAUSES`` code of ``cause``."""
    for code, name in STOP_CAUSES.items():
        if name == cause:
            return code
    raise KeyError(cause)


def link_capacity_bps(kind: str, baud: int) -> float:
    """Usable payload bandwidth of a transport, bit/s: 8N1 serial carries 8 bits in 10
    and the rest is left for the other direction and retransmissions (80 %); networks are
    budgeted at 10 Mbit/s (an old lab switch)."""
    if kind == "serial":
        return 0.8 * baud * 8 / 10
    return 10e6


def full_scale(voltage_limits: np.ndarray) -> np.ndarray:
    """Per-channel full scale of ``controls[0..1]``, V: the limit, or 256 V if unlimited."""
    lim = np.asarray(voltage_limits, dtype=float)
    return np.where(np.isfinite(lim), lim, UNLIMITED_FULL_SCALE_V)


def split3(values: np.ndarray) -> np.ndarray:
    """Split doubles into (3, n) float32 parts [hi, mid, lo] with hi + mid + lo == values."""
    d = np.asarray(values, dtype=np.float64).reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        hi = d.astype(np.float32)
        r = np.where(np.isfinite(hi), d - hi.astype(np.float64), 0.0)
        mid = r.astype(np.float32)
        lo = (r - mid.astype(np.float64)).astype(np.float32)
    return np.stack((hi, mid, lo))


def split3_pair(a: float, b: float) -> list[float]:
    """:func:`split3` of two doubles as the 6 floats [hi_a, hi_b, mid_a, mid_b, lo_a,
    lo_b] (pure Python: the host's per-step path, where numpy's call overhead dominates;
    one ``struct`` round trip a part). Both must lie within float32's range (the host
    sends the exact volts only within the full scale)."""
    pair = _F32_PAIR
    ha, hb = pair.unpack(pair.pack(a, b))
    ra, rb = a - ha, b - hb
    ma, mb = pair.unpack(pair.pack(ra, rb))
    la, lb = pair.unpack(pair.pack(ra - ma, rb - mb))
    return [ha, hb, ma, mb, la, lb]


def split3_bytes(values: list[float]) -> bytes:
    """:func:`split3` of Python floats as the little-endian float32 bytes of [hi..., mid...,
    lo...] (the served twin's per-step path: one ``struct`` call packs each part and the
    residuals are taken with C-level iteration; non-finite values and values beyond float32
    give a non-finite hi and zero mid and lo, as in :func:`split3`)."""
    n = len(values)
    s = _F32N.get(n)
    if s is None:
        s = _F32N[n] = struct.Struct(f"<{n}f")
    try:
        hb = s.pack(*values)
    except OverflowError:     # a finite value beyond float32: the general path
        return _split3_bytes_general(values)
    r = list(map(sub, values, s.unpack(hb)))
    if not isfinite(sum(r)):  # each residual is tiny, so their sum is finite unless one is not
        return _split3_bytes_general(values)
    mb = s.pack(*r)
    return hb + mb + s.pack(*map(sub, r, s.unpack(mb)))


def _split3_bytes_general(values: list[float]) -> bytes:
    """:func:`split3_bytes` for any values (``array`` gives Inf for a finite value beyond
    float32, as numpy does)."""
    hi = array("f", values)
    r = [d - h if isfinite(h) else 0.0 for d, h in zip(values, hi, strict=True)]
    mid = array("f", r)
    lo = array("f", map(sub, r, mid))
    hi.extend(mid)
    hi.extend(lo)
    if sys.byteorder == "big":
        hi.byteswap()
    return hi.tobytes()


def join3(parts: np.ndarray) -> np.ndarray:
    """Inverse of :func:`split3`: (3, n) parts -> n doubles (summed hi + mid + lo)."""
    p = np.asarray(parts, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        # -0.0 + 0.0 is +0.0: the sign of a zero travels in hi (mid and lo are +0.0 then)
        return np.copysign((p[0] + p[1]) + p[2], p[0])


def step_to_usec(step: int, period: float) -> int:
    """``time_usec`` of control step ``step`` (the step index travels as this clock), us."""
    return int(round(step * period * 1e6))


def usec_to_step(time_usec: int, period: float) -> int:
    """The control step index of a ``time_usec`` stamped by :func:`step_to_usec`."""
    return int(round(time_usec / (period * 1e6)))


def wrap_to_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi), rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def euler_to_quaternion(pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion [w, x, y, z] of (roll 0, ``pitch``, ``yaw``) in the ZYX convention, rad."""
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cp * cy, -sp * sy, sp * cy, cp * sy)


def quaternion_to_pitch_yaw(q: np.ndarray) -> tuple[float, float]:
    """(pitch, yaw) in rad of a quaternion [w, x, y, z] (ZYX convention); NaN for both if
    a component is not finite (a rig's bad sample stays bad: the clamp of the sine,
    ``max(-1, min(1, nan))``, would make it a pitch of +90 deg)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    if not math.isfinite(n):
        return math.nan, math.nan
    w, x, y, z = w / n, x / n, y / n, z / n
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return pitch, yaw
