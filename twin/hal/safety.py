"""The safety layer every rig backend is wrapped in (``sim:`` and MAVLink alike).

:class:`SafeRig` sits between the controller and any :class:`~twin.hal.base.Rig` and
enforces, on the host side:

- **explicit arming**: :meth:`SafeRig.write` before :meth:`SafeRig.arm` (or after
  ``disarm``, ``close`` or a safety stop) raises :class:`~twin.hal.base.NotArmed` and sends
  nothing, so no voltage reaches the motors;
- **NaN/Inf rejection**: a non-finite command raises
  :class:`~twin.errors.NonFiniteCommand`; the backend is disarmed (outputs zeroed);
- **clamping** to the preset's voltage limits (``saturated`` flag);
- an **angle envelope**: a measured state outside it (or non-finite) disarms the rig and
  raises :class:`~twin.hal.base.EnvelopeBreach` once;
- a **host watchdog**: if the rig clock advanced more than ``watchdog_s`` since the last
  command (the host loop stalled), the outputs latch to zero until
  :meth:`SafeRig.clear_watchdog`. It runs on the rig's clock, so it never fires on a
  lockstep rig (whose clock only moves when commanded) and the rig's own wall-clock
  watchdog covers a dead host there;
- **zero outputs on every stop path**: ``disarm``/``close`` always reach the backend,
  even when an earlier call failed.

Every :class:`~twin.hal.base.StateSample` returned carries the flags ``armed``,
``saturated`` (the previous command was clipped) and ``watchdog`` (host watchdog latched),
so recorders log them next to the backend's own flags.
"""

from __future__ import annotations

import logging
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.errors import NonFiniteCommand, TwinError
from twin.hal.base import EnvelopeBreach, NotArmed, Rig, RigBase, RigError, StateSample
from twin.plant.params import HeliParams
from twin.plant.voltages import voltage_pair

__all__ = ["Envelope", "SafeRig", "DEFAULT_WATCHDOG_S", "ENVELOPE_MARGIN_RAD"]

log = logging.getLogger(__name__)

#: Host watchdog timeout on the rig clock, s (QUARC examples use 0.1 s on a 1 kHz loop).
DEFAULT_WATCHDOG_S = 0.1
#: Default envelope margin beyond the mechanical pitch stops, rad (2 deg): the stops
#: themselves are reachable, anything past them is a sensor fault or a broken model.
ENVELOPE_MARGIN_RAD = math.radians(2.0)
_F64 = np.dtype(np.float64)
_ndarray = np.ndarray
_isfinite = math.isfinite
_INF = math.inf
#: The largest finite float: a bound clipped to it also refuses an infinite value.
_BIG = sys.float_info.max


@dataclass(frozen=True)
class Envelope:
    """Allowed region of the measured state; outside it the rig is disarmed.

    Attributes
    ----------
    pitch
        (min, max) pitch angle, rad.
    yaw
        (min, max) yaw angle, rad (the rig's yaw is unlimited by default).
    rate
        Maximum |pitch rate| and |yaw rate|, rad/s.
    """

    pitch: tuple[float, float]
    yaw: tuple[float, float] = (-math.inf, math.inf)
    rate: tuple[float, float] = (math.inf, math.inf)
    #: (min, max) of each of theta, psi, theta_dot, psi_dot as Python floats, clipped to
    #: the finite floats, for the test every control step (built once: it is frozen); a
    #: state is inside if finite and within each pair.
    bounds: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p, y = self.pitch, self.yaw
        rp, ry = min(float(self.rate[0]), _BIG), min(float(self.rate[1]), _BIG)
        object.__setattr__(self, "bounds", (
            max(float(p[0]), -_BIG), min(float(p[1]), _BIG),
            max(float(y[0]), -_BIG), min(float(y[1]), _BIG), -rp, rp, -ry, ry))

    @classmethod
    def for_params(cls, params: HeliParams, margin: float = ENVELOPE_MARGIN_RAD) -> Envelope:
        """The mechanical pitch stops of ``params`` widened by ``margin`` (rad)."""
        return cls(pitch=(params.pitch_min - margin, params.pitch_max + margin))

    def contains(self, theta: float, psi: float, dtheta: float, dpsi: float) -> bool:
        """True if the state (rad, rad/s) is finite and inside (:meth:`violation` is None)."""
        return self.violation((theta, psi, dtheta, dpsi)) is None

    def violation(self, state: np.ndarray) -> str | None:
        """Why ``state`` [theta, psi, theta_dot, psi_dot] is outside, or None if inside.

        The one envelope test of the safety layer and the served twin, run every control
        step: an array of four numbers takes a fast path on Python floats (no numpy calls
        but ``tolist``); anything else, and any state it does not find inside, goes to the
        general path, which has the last word (and the message).
        """
        try:
            # four comparisons, finiteness included: the bounds are finite (an infinite
            # value fails them) and NaN fails every comparison
            th, ps, thd, psd = state.tolist()  # type: ignore[union-attr]
            p0, p1, y0, y1, r0, r1, s0, s1 = self.bounds
            if p0 <= th <= p1 and y0 <= ps <= y1 and r0 <= thd <= r1 and s0 <= psd <= s1:
                return None
        except (AttributeError, TypeError, ValueError):
            pass   # not an array of shape (4,) (no tolist, nested rows, another size)
        return self._why(state)

    def _why(self, state: object) -> str | None:
        s = np.asarray(state, dtype=float).reshape(-1)   # ValueError: not four numbers
        if not np.all(np.isfinite(s)):
            return f"non-finite state {s.tolist()}"
        theta, psi, dtheta, dpsi = s
        if not self.pitch[0] <= theta <= self.pitch[1]:
            return (f"pitch {_num(theta)} rad outside [{_num(self.pitch[0])}, "
                    f"{_num(self.pitch[1])}]")
        if not self.yaw[0] <= psi <= self.yaw[1]:
            return f"yaw {_num(psi)} rad outside [{_num(self.yaw[0])}, {_num(self.yaw[1])}]"
        if abs(dtheta) > self.rate[0] or abs(dpsi) > self.rate[1]:
            return (f"rates [{_num(dtheta, 3)}, {_num(dpsi, 3)}] rad/s beyond "
                    f"{list(self.rate)}")
        return None


def _num(x: float, digits: int = 4) -> str:
    """``x`` with ``digits`` decimals, or in exponent form past 1e9 (a rig's garbage, such
    as 1e308 rad, is then a short number in the message, not 309 digits)."""
    x = float(x)
    return f"{x:.{digits}f}" if abs(x) < 1e9 else f"{x:.{digits}g}"


class SafeRig(RigBase):
    """Wrap ``rig`` in the shared safety layer; implements :class:`~twin.hal.base.Rig`.

    Parameters
    ----------
    rig
        Any backend (:class:`~twin.hal.sim.SimRig`, :class:`~twin.hal.mavlink.MavlinkRig`).
    voltage_limits
        [Vp_max, Vy_max], V (default: the backend's ``params.voltage_limits``; inf = none).
    envelope
        State envelope (default :meth:`Envelope.for_params` of the backend's parameters).
    watchdog_s
        Host watchdog timeout on the rig clock, s; ``None`` disables it.

    Attributes
    ----------
    last_sent
        The voltages [Vp, Vy] (V) the last ``write`` passed to the backend (zero when
        nothing was sent); the closed loop logs it as ``u_sent``. A command inside the
        limits is passed as given: ``last_sent`` is then the caller's own array (as a
        backend's is), so copy it to keep it past the caller's next change of that array.
    voltage_limits
        The clamp [Vp_max, Vy_max], V: a read-only copy (assign a new array to change it).
    envelope
        The :class:`Envelope` (frozen: assign a new one to change it).
    watchdog_s
        The host watchdog timeout, s, or None (assigning it takes effect at once).
    armed, saturated, watchdog_latched
        Current safety state.
    stop_reason
        Why the layer disarmed on its own (envelope, non-finite command), else None.
    """

    def __init__(
        self,
        rig: Rig,
        *,
        voltage_limits: np.ndarray | None = None,
        envelope: Envelope | None = None,
        watchdog_s: float | None = DEFAULT_WATCHDOG_S,
    ) -> None:
        self.rig = rig
        self.params: HeliParams = rig.params
        self.period: float = rig.period
        self.voltage_limits = (self.params.voltage_limits if voltage_limits is None
                               else voltage_limits)
        self.envelope = Envelope.for_params(self.params) if envelope is None else envelope
        self.last_sent = np.zeros(2)
        self.armed = False
        self.saturated = False
        self.watchdog_latched = False
        self.stop_reason: str | None = None
        # The host watchdog on the rig clock: the rig time of the read before the last
        # command (inf: no command since arming or the last clear), that of the last read
        # (inf: none yet), and the rig time past which it latches (their sum with the
        # timeout: inf while it cannot fire), so that a read tests one float.
        self._t_last_write = _INF
        self._t_last_read = _INF
        self._deadline = _INF
        self.watchdog_s = watchdog_s
        # A backend whose every read builds a new sample with its own flags dict (SimRig
        # says so) gets its safety flags added in place: no copy, no second sample.
        self._fresh = bool(rig.fresh_samples)

    @property
    def voltage_limits(self) -> np.ndarray:
        """The clamp [Vp_max, Vy_max], V (read-only; assign a new array to change it)."""
        return self._voltage_limits

    @voltage_limits.setter
    def voltage_limits(self, limits: np.ndarray) -> None:
        lim = np.asarray(limits, dtype=float).copy()
        if not np.all(lim >= 0.0):
            raise ValueError(f"voltage limits must be >= 0 V (inf: none), got {lim.tolist()}")
        lim.setflags(write=False)
        flat = lim.reshape(-1)
        # write's clamp bounds as Python floats, clipped to the finite floats: a command
        # inside them is finite
        vp, vy = min(float(flat[0]), _BIG), min(float(flat[-1]), _BIG)
        self._voltage_limits = lim
        self._vlim = (-vp, vp, -vy, vy)

    @property
    def envelope(self) -> Envelope:
        """The state :class:`Envelope` (frozen: assign a new one to change it)."""
        return self._envelope

    @envelope.setter
    def envelope(self, envelope: Envelope) -> None:
        self._envelope = envelope
        self._bounds = envelope.bounds   # read's test, without a call per step

    @property
    def watchdog_s(self) -> float | None:
        """The host watchdog timeout on the rig clock, s (None: disabled)."""
        return self._watchdog_s

    @watchdog_s.setter
    def watchdog_s(self, limit: float | None) -> None:
        self._watchdog_s = limit
        self._wd = _INF if limit is None else float(limit)
        self._deadline = self._t_last_write + self._wd

    @property
    def lockstep(self) -> bool:  # type: ignore[override]
        """The backend's (a MAVLink rig learns it from the rig at open)."""
        return self.rig.lockstep

    def link_quality(self) -> dict[str, Any] | None:
        """The backend's link figures (None: no link)."""
        return self.rig.link_quality()

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Open the backend; outputs stay unpowered."""
        self.armed = False
        self.last_sent = np.zeros(2)
        self.stop_reason = None
        self.rig.open()

    def arm(self) -> None:
        """Arm the backend; clears a latched host watchdog (arming is the explicit clear)."""
        self.rig.arm()
        self.armed = True
        self.watchdog_latched = False
        self.stop_reason = None
        self._t_last_write = self._deadline = _INF

    def read(self) -> StateSample:
        """Backend sample with envelope and watchdog checks and the safety flags added.

        Raises
        ------
        EnvelopeBreach
            The first time a sample leaves the envelope while armed (the rig is disarmed).
        """
        sample = self.rig.read()
        t = self._t_last_read = sample.t
        armed = self.armed
        if armed:
            # Envelope.violation's fast path inline (a call less per step): four floats of
            # an array of shape (4,) within the bounds (finite: NaN and inf fail them);
            # anything else goes to violation, which has the last word
            try:
                th, ps, thd, psd = sample.state.tolist()
                p0, p1, y0, y1, r0, r1, s0, s1 = self._bounds
                if p0 <= th <= p1 and y0 <= ps <= y1 and r0 <= thd <= r1 and s0 <= psd <= s1:
                    why = None
                else:
                    why = self._envelope.violation(sample.state)
            except (AttributeError, TypeError, ValueError):
                why = self._envelope.violation(sample.state)
            if why is not None:
                self._safety_stop(f"envelope breach: {why}")
                raise EnvelopeBreach(why)
            if t > self._deadline:   # no command for more than watchdog_s of rig time
                self._trip_watchdog(t)
        # the backend's flags, then the safety flags: in the backend's own dict where every
        # read builds a new one (no copy, no second sample), else in a copy
        fresh = self._fresh
        flags = sample.flags if fresh else dict(sample.flags)
        flags["armed"] = armed
        flags["saturated"] = self.saturated
        flags["watchdog"] = self.watchdog_latched
        if fresh:
            return sample
        return StateSample(sample.seq, t, sample.state, sample.tau, sample.true_state, flags,
                           sample.rotor_speed)

    def write(self, u_d: np.ndarray) -> None:
        """Clamp and send ``u_d`` = [Vp, Vy] (V); zeros while the watchdog is latched.

        Raises
        ------
        NotArmed
            Before ``arm`` or after a stop; nothing is sent.
        NonFiniteCommand
            ``u_d`` holds NaN or Inf; the backend is disarmed (outputs zeroed).
        ValueError
            ``u_d`` does not have two elements.
        """
        if not self.armed:
            raise NotArmed("write() while disarmed: no voltage is applied")
        if type(u_d) is not _ndarray or u_d.dtype is not _F64:
            return self.write(np.array(voltage_pair(u_d)))   # any other form of two numbers
        # voltage_pair's fast path, inline: a float64 array of shape (2,) is two floats by
        # ``tolist``; another shape raises here and goes the same way. Inside the limits
        # (so finite: they are clipped to the finite floats) is the common case and needs
        # no other test; it is a branch, not a value, so that the interpreter's fast float
        # comparison runs.
        n0, p0, n1, p1 = self._vlim
        try:
            u0, u1 = u_d.tolist()
            if n0 <= u0 <= p0 and n1 <= u1 <= p1:   # TypeError: rows, not floats
                inside = True
            else:
                inside = False
        except (TypeError, ValueError):
            return self.write(np.array(voltage_pair(u_d)))   # ValueError: not two numbers
        if not inside and not (_isfinite(u0) and _isfinite(u1)):
            self._safety_stop(f"non-finite command {[u0, u1]}")
            raise NonFiniteCommand(f"non-finite command u_d={[u0, u1]}; rig disarmed")
        # The host watchdog is judged in ``read``, on the same rig time and last write this
        # command follows (``write`` moves neither before it sends): a stall has latched it
        # there already, so ``write`` only obeys the latch.
        if self.watchdog_latched:
            sent = np.zeros(2)
        elif inside:
            self.saturated = False
            # unchanged: the caller's array itself, as SimRig and the MAVLink host keep it
            # (a copy per step cost about 1 200 instructions, an eighth of the layer)
            sent = u_d
        else:
            self.saturated = True
            sent = np.array((n0 if u0 < n0 else (p0 if u0 > p0 else u0),
                             n1 if u1 < n1 else (p1 if u1 > p1 else u1)))
        self.rig.write(sent)
        self.last_sent = sent
        t = self._t_last_write = self._t_last_read
        self._deadline = t + self._wd

    def clear_watchdog(self) -> None:
        """Explicitly re-enable the outputs after a host-watchdog trip."""
        if self.watchdog_latched:
            log.info("host watchdog cleared")
        self.watchdog_latched = False
        self._t_last_write = self._deadline = _INF

    def disarm(self) -> None:
        """Zero and disable the outputs (always reaches the backend)."""
        self.armed = False
        self.last_sent = np.zeros(2)
        self.rig.disarm()

    def close(self) -> None:
        """Disarm, then close the backend, even if disarming failed."""
        try:
            self.disarm()
        finally:
            self.rig.close()

    # ------------------------------------------------------------------ internals
    def _trip_watchdog(self, t_rig: float) -> None:
        """Latch the outputs at zero: the rig clock passed the deadline of the last command."""
        if not self.watchdog_latched:
            self.watchdog_latched = True
            log.warning("host watchdog: no command for %.3f s of rig time; outputs latched "
                        "at zero until clear_watchdog()", t_rig - self._t_last_write)
        self._deadline = _INF   # latched until clear_watchdog() or arm()

    def _safety_stop(self, reason: str) -> None:
        self.stop_reason = reason
        log.error("safety stop: %s", reason)
        try:
            self.disarm()
        except (RigError, TwinError, OSError) as exc:  # the link may be why we stop; the
            log.error("disarm during safety stop failed: %s", exc)   # reason is recorded

    # ------------------------------------------------------------------ backend extras
    # Named one by one, not by a class-level ``__getattr__``: on CPython 3.11 that hook costs
    # every attribute of this class its specialised lookup (about 6k of the layer's 23k
    # instructions per control step). Reach any other extra through ``rig``.
    @property
    def twin(self) -> object:
        """The ``sim:`` backend's :class:`~twin.plant.twin.Twin` (AttributeError elsewhere)."""
        return self.rig.twin  # type: ignore[attr-defined]

    @property
    def qmap(self) -> object:
        """The ``quanser:`` backend's channel map (AttributeError elsewhere)."""
        return self.rig.qmap  # type: ignore[attr-defined]
