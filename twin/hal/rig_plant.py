"""Any HAL rig as the plant the MAVLink rig server steps (``heli2dof rig --plant URI``).

:class:`~twin.hal.mavlink.server.RigServer` steps a :class:`~twin.plant.twin.Twin`: ``reset``,
``step``, ``state``, ``measured``, ``tau``, ``time``, ``steps``, ``control_period``,
``params``. :class:`RigPlant` gives a rig from :func:`~twin.hal.uri.open_rig` (its own
:class:`~twin.hal.safety.SafeRig` included) that same face, so a host on another machine
drives real hardware (a ``quanser:`` rig, say) with the whole MAVLink session, signing and
safety profile.

What differs from the twin:

- ``reset`` cannot put a real rig into a state: it (re)opens the rig where it stands, at its
  rest pose (its encoders are zeroed there); the state asked for is ignored. A rig opened and
  not yet stepped is not reopened.
- ``step(u)`` writes ``u`` and then reads the next sample, which blocks until the rig's clock
  delivers it: on hardware the rig's clock paces the server. The rig is armed at the first
  non-zero command of an episode (the free-running server steps zeros between sessions: the
  rig then stays disarmed and is only read); :meth:`disarm` (the server calls it when a
  session ends) zeroes it.
- A :class:`~twin.hal.base.RigError` in a step (a board fault, the board's watchdog, the
  envelope) becomes a :class:`PlantFailure`, a :class:`~twin.errors.TwinError`, which the
  server handles as a twin failure: the session ends (``twin-failure``) and the owner is told.
- ``state`` is the measured state where the rig knows no true one.
"""

from __future__ import annotations

import logging

import numpy as np

from twin.errors import TwinError
from twin.hal.base import Rig, RigError, StateSample

__all__ = ["RigPlant", "PlantFailure"]

log = logging.getLogger(__name__)


class PlantFailure(TwinError):
    """The served rig failed during a step (its outputs are zeroed by its backend)."""


class RigPlant:
    """``rig`` behind the stepping interface of :class:`~twin.plant.twin.Twin`.

    Parameters
    ----------
    rig
        A rig from :func:`~twin.hal.uri.open_rig`, not yet open.
    """

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.params = rig.params
        self.control_period = rig.period
        self.is_open = False
        self.armed = False
        self._sample: StateSample | None = None
        self._steps = 0

    def reset(self, theta: float = 0.0, psi: float = 0.0, theta_dot: float = 0.0,
              psi_dot: float = 0.0, *, tau: np.ndarray | None = None) -> np.ndarray:
        """Start an episode from where the rig rests (the state asked for is ignored)."""
        if not (self.is_open and self._steps == 0 and not self.armed):
            if self.is_open:
                self.close()
            self.rig.open()
            self.is_open = True
            self._sample = self.rig.read()
        self._steps = 0
        return self.state

    def step(self, u_d: np.ndarray | tuple[float, float]) -> None:
        """Apply ``u_d`` = [Vp, Vy] (V) for one period of the rig's clock.

        Raises
        ------
        PlantFailure
            The rig failed or stopped (the message is its error).
        """
        u = np.asarray(u_d, dtype=float)
        try:
            if not self.armed and np.any(u != 0.0):
                self.rig.arm()
                self.armed = True
            if self.armed:
                self.rig.write(u)
            self._sample = self.rig.read()
        except RigError as exc:
            self.armed = False
            raise PlantFailure(f"{type(exc).__name__}: {exc}") from exc
        self._steps += 1

    def disarm(self) -> None:
        """Zero the rig's outputs (the end of a session)."""
        if self.armed:
            self.armed = False
            try:
                self.rig.disarm()
            except RigError as exc:
                log.error("disarming the served rig failed: %s", exc)

    def close(self) -> None:
        """Disarm and release the rig."""
        self.armed = False
        if self.is_open:
            self.is_open = False
            self.rig.close()

    @property
    def _last(self) -> StateSample:
        if self._sample is None:
            raise PlantFailure("the served rig has not been opened")
        return self._sample

    @property
    def state(self) -> np.ndarray:
        """The rig's true state where it knows it, else the measured one."""
        s = self._last
        return (s.state if s.true_state is None else s.true_state).copy()

    @property
    def measured(self) -> np.ndarray:
        """The measured state [theta, psi, theta_dot, psi_dot], rad and rad/s."""
        return self._last.state.copy()

    @property
    def measured_rotor_speed(self) -> np.ndarray | None:
        """The rotor speeds the rig's tachometers report [main, tail], rad/s, or None."""
        w = self._last.rotor_speed
        return None if w is None else np.asarray(w, dtype=float).copy()

    @property
    def tau(self) -> np.ndarray:
        """The voltages the rig reports as applied [Vp, Vy], V."""
        return np.asarray(self._last.tau, dtype=float).copy()

    @property
    def time(self) -> float:
        """The rig's clock, s."""
        return float(self._last.t)

    @property
    def steps(self) -> int:
        """Periods stepped since the episode began."""
        return self._steps
