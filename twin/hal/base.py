"""The one rig interface every backend implements (sim twin, MAVLink rig).

Lifecycle, after ros2_control and the QUARC HIL API::

    open -> arm -> (read, write) at a fixed period -> disarm -> close

``read`` returns a :class:`StateSample` (timestamp and sequence number included);
``write`` sends desired voltages. No voltage reaches the motors before ``arm`` or after
``disarm``/``close``; safety (clamping, envelope, watchdog) lives in
:mod:`twin.hal.safety`, shared by every backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin.plant.params import HeliParams

__all__ = ["StateSample", "Rig", "RigBase", "RigError", "LinkLost", "NotArmed", "EnvelopeBreach",
           "RigWatchdogTripped", "SigningError", "RigBusy", "RigStopped", "ProfileMismatch",
           "LatencyExceeded", "StaleState"]


class RigError(RuntimeError):
    """Base class of HAL errors."""


class LinkLost(RigError):
    """The link to the rig is gone (missed heartbeats or state messages)."""


class NotArmed(RigError):
    """A command was written while the rig was not armed."""


class EnvelopeBreach(RigError):
    """A measured angle or rate left the safety envelope; the rig was disarmed."""


class RigBusy(RigError):
    """The rig is armed by (in a session with) another host and refused this one."""


class RigStopped(RigError):
    """The rig reported that it stopped driving the motors while this host had it armed.

    Attributes
    ----------
    cause
        What the rig said: ``disarm``, ``estop``, ``watchdog``, ``envelope``, ``owner-lost``,
        ``twin-failure``, ``shutdown``, ``bad-command`` or ``unknown``.
    """

    def __init__(self, message: str, cause: str = "unknown") -> None:
        super().__init__(message)
        self.cause = cause


class RigWatchdogTripped(RigStopped):
    """The rig's own watchdog zeroed and latched its outputs; a re-arm is required."""

    def __init__(self, message: str, cause: str = "watchdog") -> None:
        super().__init__(message, cause)


class StaleState(RigError):
    """The rig's state stopped updating while its samples kept arriving (a stuck sensor or
    estimator): their measurement time stood still, or, from a rig that sends no time of
    its own, the state stayed bit for bit the same while the commands moved."""


class ProfileMismatch(RigError):
    """The rig's stated profile (full scale, period, limits, envelope, messages, link
    bandwidth) does not match what this host would command."""


class LatencyExceeded(RigError):
    """The measured round trip to a real-time rig exceeded the allowed bound."""


class SigningError(RigError):
    """A MAVLink signing key file is missing, unreadable or malformed."""


@dataclass(slots=True)
class StateSample:
    """One state sample from a rig (read-only by convention: a rig builds a new one per read).

    Attributes
    ----------
    seq
        Sequence number, incremented by the rig per sample.
    t
        Rig timestamp, s.
    state
        Measured [theta, psi, theta_dot, psi_dot], rad and rad/s.
    tau
        Voltages the rig reports as applied [Vp, Vy], V.
    true_state
        The exact state where the rig knows it (the twin), else None.
    flags
        Named boolean status bits (e.g. ``watchdog``, ``saturated``, ``armed``).
    rotor_speed
        Measured rotor speeds [main, tail], rad/s, where the rig has tachometers (the
        physical structure's ``rotor_speed_sensor``), else None.

    Notes
    -----
    Slotted (no attribute but the fields can be set) and not frozen: every control step
    builds a sample and reads about 13 of its attributes. On CPython 3.11 a frozen
    dataclass's construction (``object.__setattr__`` per field) costs about 7 000
    instructions more per sample than plain slot stores, and an instance ``__dict__`` filled
    through ``self.__dict__`` is a split dict, on which the specialised attribute load
    deoptimises (about 290 instructions a load instead of about 30).
    """

    seq: int
    t: float
    state: np.ndarray
    tau: np.ndarray
    true_state: np.ndarray | None = None
    flags: dict[str, bool] = field(default_factory=dict)
    rotor_speed: np.ndarray | None = None

    def __init__(self, seq: int, t: float, state: np.ndarray, tau: np.ndarray,
                 true_state: np.ndarray | None = None,
                 flags: dict[str, bool] | None = None,
                 rotor_speed: np.ndarray | None = None) -> None:
        # the generated __init__ less its default_factory call (a new dict unless given)
        self.seq = seq
        self.t = t
        self.state = state
        self.tau = tau
        self.true_state = true_state
        self.flags = {} if flags is None else flags
        self.rotor_speed = rotor_speed


@runtime_checkable
class Rig(Protocol):
    """A 2-DOF helicopter, simulated or real.

    Besides the lifecycle, a rig declares what the closed loop, the CLI and the envs need to
    know about it (no caller probes for an attribute; :class:`RigBase` gives the defaults):

    - :attr:`lockstep`: whether it advances only when commanded;
    - :attr:`last_sent`: what its last ``write`` passed towards the plant;
    - :meth:`link_quality`: its link's figures, or None for a rig without a link;
    - :attr:`fresh_samples`: whether every ``read`` returns a sample of its own.
    """

    params: HeliParams
    period: float  #: control period, s
    #: True if the rig advances only when commanded (``sim:``, a lockstep MAVLink rig): it
    #: has no clock of its own that a slow host could fall behind. False for a rig with its
    #: own clock (a free-running MAVLink rig, a ``quanser:`` board): samples can be missed.
    lockstep: bool
    #: Every :meth:`read` returns a new sample with its own arrays and flags dict (the
    #: safety layer may then add its flags in place).
    fresh_samples: bool
    #: The voltages [Vp, Vy] (V) the last :meth:`write` passed towards the plant, after
    #: whatever this layer clamps (zeros before the first write); logged as ``u_sent``.
    last_sent: np.ndarray

    def open(self) -> None:
        """Connect; the motors stay unpowered."""

    def arm(self) -> None:
        """Enable the outputs (explicit, required before any voltage is applied)."""

    def read(self) -> StateSample:
        """The latest state sample (blocks at most one period on real rigs)."""

    def write(self, u_d: np.ndarray) -> None:
        """Send desired voltages [Vp, Vy] (V) for the next period."""

    def disarm(self) -> None:
        """Zero and disable the outputs."""

    def close(self) -> None:
        """Zero the outputs and release the link."""

    def link_quality(self) -> dict[str, Any] | None:
        """The link's figures (round trips p50/p99/max, resends, loss; JSON-ready), or None
        for a rig without a link (``sim:``, a board on the host's bus)."""


#: ``last_sent`` before any write: zeros, read-only (a backend assigns its own array).
_NOTHING_SENT = np.zeros(2)
_NOTHING_SENT.setflags(write=False)


class RigBase:
    """The declared capabilities of :class:`Rig` with their defaults; a backend subclasses
    it and overrides what differs (and sets ``self.last_sent`` in ``write``).

    The defaults are those of a rig that steps per command, builds no fresh samples and has
    no link: a test's stand-in rig needs nothing more.
    """

    lockstep: bool = True
    fresh_samples: bool = False
    last_sent: np.ndarray = _NOTHING_SENT

    def link_quality(self) -> dict[str, Any] | None:
        """None: no link (see :meth:`Rig.link_quality`)."""
        return None
