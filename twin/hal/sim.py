"""``sim:`` backend: the in-process MuJoCo twin behind the :class:`~twin.hal.base.Rig` API.

Writing a command advances the twin exactly one control period (lockstep), so a
closed loop on ``sim:`` is deterministic and as fast as the physics allows.
"""

from __future__ import annotations

import numpy as np

from twin.hal.base import NotArmed, RigBase, StateSample
from twin.plant.params import HeliParams
from twin.plant.twin import Twin

__all__ = ["SimRig"]


class SimRig(RigBase):
    """The twin as a rig.

    Every :meth:`read` builds a new sample with its own arrays and flags dict
    (:attr:`fresh_samples`: the safety layer adds its flags to that dict in place).

    Parameters
    ----------
    params
        Preset name, TOML path or parameter set of the plant.
    backlash
        Model the gear slack (default ``True``).
    initial_state
        [theta, psi, theta_dot, psi_dot] at open, rad and rad/s (default level, at rest).
    lock
        ``"yaw"`` or ``"pitch"``: that axis clamped (``Twin(lock=)``); None: both free.
    """

    #: Every read returns a new sample with its own arrays and flags dict.
    fresh_samples = True

    def __init__(
        self,
        params: str | HeliParams = "paper",
        *,
        backlash: bool = True,
        initial_state: np.ndarray | None = None,
        lock: str | None = None,
    ) -> None:
        self.twin = Twin(params, backlash=backlash, lock=lock)
        self.params = self.twin.params
        self.period = self.twin.control_period
        self.initial_state = (np.zeros(4) if initial_state is None
                              else np.asarray(initial_state, dtype=float))
        self.armed = False
        self.is_open = False

    def open(self) -> None:
        """Reset the twin to the initial state with the motors off."""
        self.twin.reset(*self.initial_state)
        self.is_open = True
        self.armed = False

    def arm(self) -> None:
        """Enable the outputs."""
        self.armed = True

    def read(self) -> StateSample:
        """The twin's current sample (measured, applied tau and the true state).

        Every call returns a new sample with its own arrays (callers may keep them).
        """
        steps, t, true, measured, tau, rotors = self.twin.sample()
        # positional: the frozen dataclass's keyword path costs about 0.4 us more per step
        return StateSample(steps, t, measured, tau, true, {"armed": self.armed}, rotors)

    def write(self, u_d: np.ndarray) -> None:
        """Apply ``u_d`` (V) for one period; zero volts while disarmed raise NotArmed."""
        if not self.armed:
            raise NotArmed("write() before arm(): no voltage is applied")
        self.twin.step(u_d)
        self.last_sent = u_d   # the caller's array (no copy per step); the twin clamps it

    def idle(self) -> None:
        """Advance one period with the motors at zero (used after a safe stop)."""
        self.twin.step(np.zeros(2))

    def disarm(self) -> None:
        """Disable the outputs."""
        self.armed = False

    def close(self) -> None:
        """Disarm and release."""
        self.armed = False
        self.is_open = False
