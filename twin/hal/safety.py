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
from dataclasses import dataclass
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
_isfinite = math.isfinite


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

    @classmethod
    def for_params(cls, params: HeliParams, margin: float = ENVELOPE_MARGIN_RAD) -> Envelope:
        """The mechanical pitch stops of ``params`` widened by ``margin`` (rad)."""
        return cls(pitch=(params.pitch_min - margin, params.pitch_max + margin))

    def contains(self, theta: float, psi: float, dtheta: float, dpsi: float) -> bool:
        """True if the finite state (rad, rad/s) is inside (scalar: the served twin checks
        every step); False sends the caller to :meth:`violation` for the last word."""
        p, y, r = self.pitch, self.yaw, self.rate
        return (math.isfinite(theta + psi + dtheta + dpsi) and p[0] <= theta <= p[1]
                and y[0] <= psi <= y[1] and abs(dtheta) <= r[0] and abs(dpsi) <= r[1])

    def violation(self, state: np.ndarray) -> str | None:
        """Why ``state`` [theta, psi, theta_dot, psi_dot] is outside, or None if inside."""
        s = np.asarray(state, dtype=float)
        if not np.all(np.isfinite(s)):
            return f"non-finite state {s.tolist()}"
        theta, psi, dtheta, dpsi = s
        if not self.pitch[0] <= theta <= self.pitch[1]:
            return f"pitch {theta:.4f} rad outside [{self.pitch[0]:.4f}, {self.pitch[1]:.4f}]"
        if not self.yaw[0] <= psi <= self.yaw[1]:
            return f"yaw {psi:.4f} rad outside [{self.yaw[0]:.4f}, {self.yaw[1]:.4f}]"
        if abs(dtheta) > self.rate[0] or abs(dpsi) > self.rate[1]:
            return f"rates [{dtheta:.3f}, {dpsi:.3f}] rad/s beyond {list(self.rate)}"
        return None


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
        nothing was sent); the closed loop logs it as ``u_sent``.
    voltage_limits
        The clamp [Vp_max, Vy_max], V: a read-only array (assign a new one to change it;
        ``write`` caches it as floats per array object).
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
        limits = self.params.voltage_limits if voltage_limits is None else voltage_limits
        self.voltage_limits = np.asarray(limits, dtype=float).copy()
        self.voltage_limits.setflags(write=False)  # assign a new array to change the limits
        self.envelope = Envelope.for_params(self.params) if envelope is None else envelope
        self.watchdog_s = watchdog_s
        self.last_sent = np.zeros(2)
        self.armed = False
        self.saturated = False
        self.watchdog_latched = False
        self.stop_reason: str | None = None
        self._t_last_write: float | None = None
        self._t_last_read: float | None = None
        # Hot-path caches (Python floats), rebuilt if ``envelope`` / ``voltage_limits`` are
        # replaced; the checks they feed are the same as Envelope.violation and np.clip.
        self._env_of: Envelope | None = None
        self._bounds = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._vlim_of: np.ndarray | None = None
        self._vlim = (math.inf, math.inf)
        # A backend whose every read builds a new sample with its own flags dict (SimRig
        # says so) gets its safety flags added in place: no copy, no second sample.
        self._fresh = bool(rig.fresh_samples)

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
        self._t_last_write = None

    def read(self) -> StateSample:
        """Backend sample with envelope and watchdog checks and the safety flags added.

        Raises
        ------
        EnvelopeBreach
            The first time a sample leaves the envelope while armed (the rig is disarmed).
        """
        sample = self.rig.read()
        t = sample.t
        self._t_last_read = t
        armed = self.armed
        if armed:
            state = sample.state
            if self.envelope is not self._env_of:
                self._cache_envelope()
            # The common case on scalar floats: a float64 (4,) state inside the bounds (the
            # sum is non-finite if any entry is: a finite-overflow sum only takes the slow
            # path; NaN fails every comparison). Anything else goes to Envelope.violation,
            # which has the last word (and the message).
            if type(state) is np.ndarray and state.shape == (4,) and state.dtype is _F64:
                th, ps, thd, psd = state.tolist()
                p0, p1, y0, y1, rp, ry = self._bounds
                inside = (_isfinite(th + ps + thd + psd) and p0 <= th <= p1
                          and y0 <= ps <= y1 and abs(thd) <= rp and abs(psd) <= ry)
            else:
                inside = False   # not a float64 (4,) array: Envelope.violation judges it
            if not inside:
                why = self.envelope.violation(state)
                if why is not None:
                    self._safety_stop(f"envelope breach: {why}")
                    raise EnvelopeBreach(why)
            t_write, limit = self._t_last_write, self.watchdog_s
            # _check_watchdog inline (the common case: no trip, one comparison)
            if (t_write is not None and limit is not None and not self.watchdog_latched
                    and t - t_write > limit):
                self._check_watchdog(t)
            armed = self.armed
        # the backend's flags, then the safety flags
        if self._fresh:
            flags = sample.flags
            flags["armed"] = armed
            flags["saturated"] = self.saturated
            flags["watchdog"] = self.watchdog_latched
            return sample
        flags = dict(sample.flags)
        flags["armed"] = armed
        flags["saturated"] = self.saturated
        flags["watchdog"] = self.watchdog_latched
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
        pair = type(u_d) is np.ndarray and u_d.shape == (2,) and u_d.dtype is _F64
        if pair:
            u0, u1 = u_d.tolist()   # voltage_pair's fast path, inline
        else:
            u0, u1 = voltage_pair(u_d)
        if not (_isfinite(u0) and _isfinite(u1)):
            self._safety_stop(f"non-finite command {[u0, u1]}")
            raise NonFiniteCommand(f"non-finite command u_d={[u0, u1]}; rig disarmed")
        # The host watchdog is judged in ``read``, on the same rig time and last write this
        # command follows (``write`` moves neither before it sends): a stall has latched it
        # there already, so ``write`` only obeys the latch.
        if self.watchdog_latched:
            sent = np.zeros(2)
        else:
            if self._vlim_of is not self.voltage_limits:
                self._cache_limits()
            vp, vy = self._vlim
            s0 = -vp if u0 < -vp else (vp if u0 > vp else u0)
            s1 = -vy if u1 < -vy else (vy if u1 > vy else u1)
            saturated = self.saturated = s0 != u0 or s1 != u1
            # the layer's own array (the backend may keep it): a float64 pair inside the
            # limits is copied as it is (cheaper than an array of the two floats)
            sent = u_d.copy() if pair and not saturated else np.array((s0, s1))
        self.rig.write(sent)
        self.last_sent = sent
        self._t_last_write = self._t_last_read

    def clear_watchdog(self) -> None:
        """Explicitly re-enable the outputs after a host-watchdog trip."""
        if self.watchdog_latched:
            log.info("host watchdog cleared")
        self.watchdog_latched = False
        self._t_last_write = None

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
    def _cache_envelope(self) -> None:
        env = self.envelope
        self._bounds = (float(env.pitch[0]), float(env.pitch[1]), float(env.yaw[0]),
                        float(env.yaw[1]), float(env.rate[0]), float(env.rate[1]))
        self._env_of = env

    def _cache_limits(self) -> None:
        lim = np.asarray(self.voltage_limits, dtype=float).reshape(-1)
        self._vlim = (float(lim[0]), float(lim[-1]))
        self._vlim_of = self.voltage_limits

    def _check_watchdog(self, t_rig: float) -> None:
        if (self.watchdog_s is None or self.watchdog_latched or self._t_last_write is None):
            return
        if t_rig - self._t_last_write > self.watchdog_s:
            self.watchdog_latched = True
            log.warning("host watchdog: no command for %.3f s of rig time; outputs latched "
                        "at zero until clear_watchdog()", t_rig - self._t_last_write)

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
