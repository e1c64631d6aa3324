"""Open-loop excitation profiles for identification experiments (not a feedback law).

The "controller" ignores the measured state and the reference and emits a voltage
profile ``u_d(t) = offset + amplitude * s(t)`` per channel [Vp, Vy], where ``s(t)`` is one
of:

``steps``
    a staircase of levels drawn uniformly from [-1, 1], each held for ``hold_s``;
``chirp``
    a sine whose frequency sweeps logarithmically from ``f0_hz`` to ``f1_hz`` over
    ``sweep_s`` and then repeats (the yaw channel is a quarter period behind the pitch
    channel so the two are not collinear);
``prbs``
    a pseudo-random binary sequence of +-1 that may switch every ``clock_s``.

It runs through the same HAL and safety layer as any law (limits, envelope and watchdog
hold), so the recording of an excitation run is what ``heli2dof calibrate`` reads. The
random profiles come from ``numpy.random.default_rng(seed)`` and are redrawn identically
on :meth:`reset`: same seed, same profile.

A constant step from rest, the classic Quanser experiment, is ``amplitude = 0`` with the
step voltage as ``offset``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference, check_dt, state_floats
from controllers.gains import Gains, gain
from controllers.model import HeliModel

__all__ = ["EXCITATIONS", "ExcitationGains", "ExcitationController"]

#: Valid profile names (CLI choices).
EXCITATIONS: tuple[str, ...] = ("steps", "chirp", "prbs")


@dataclass(frozen=True)
class ExcitationGains(Gains):
    """Settings of an excitation profile.

    Attributes
    ----------
    excitation
        One of :data:`EXCITATIONS`.
    amplitude, offset
        Per channel [Vp, Vy], V.
    seed
        Seed of the random profiles (steps, prbs), integer.
    hold_s
        Hold time of each level of ``steps``, s.
    clock_s
        Clock period of ``prbs``, s.
    f0_hz, f1_hz, sweep_s
        Start and end frequency and sweep time of ``chirp``, Hz and s.
    """

    excitation: str = gain("steps", "choice", choices=EXCITATIONS, doc="profile")
    amplitude: Any = gain((2.0, 2.0), "pair", unit="V", doc="amplitude [Vp, Vy]")
    offset: Any = gain((0.0, 0.0), "pair", unit="V", doc="offset [Vp, Vy]")
    seed: int = gain(0, "int", doc="seed of the random profiles")
    hold_s: float = gain(2.5, "float", unit="s", positive=True, doc="level hold of steps")
    clock_s: float = gain(0.25, "float", unit="s", positive=True, doc="clock of prbs")
    f0_hz: float = gain(0.05, "float", unit="Hz", positive=True, doc="chirp start frequency")
    f1_hz: float = gain(2.0, "float", unit="Hz", positive=True, doc="chirp end frequency")
    sweep_s: float = gain(20.0, "float", unit="s", positive=True, doc="chirp sweep time")


class ExcitationController:
    """Open-loop voltage profile with the :class:`~controllers.base.Controller` interface.

    Parameters
    ----------
    model
        Nominal model (unused: the profile is open loop; accepted for the registry).
    dt
        Control period, s.
    **settings
        Fields of :class:`ExcitationGains`; an unknown keyword raises ``TypeError``.
    """

    name = "excitation"

    def __init__(self, model: HeliModel, dt: float, **settings: Any) -> None:
        self.dt = check_dt(dt)
        self.gains = g = ExcitationGains(**settings)
        self._amplitude = np.array(g.amplitude, dtype=float)
        self._offset = np.array(g.offset, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Redraw the random levels from the seed (the same profile every time)."""
        self._rng = np.random.default_rng(self.gains.seed)
        self._levels: list[np.ndarray] = []

    def _level(self, index: int, binary: bool) -> np.ndarray:
        while len(self._levels) <= index:   # drawn in order, so any t gives the same value
            draw = self._rng.uniform(-1.0, 1.0, 2)
            self._levels.append(np.where(draw >= 0.0, 1.0, -1.0) if binary else draw)
        return self._levels[index]

    def shape(self, t: float) -> np.ndarray:
        """The normalised profile s(t) in [-1, 1] per channel at time ``t`` (s)."""
        g = self.gains
        if g.excitation == "steps":
            return self._level(int(t // g.hold_s), binary=False)
        if g.excitation == "prbs":
            return self._level(int(t // g.clock_s), binary=True)
        tau = t % g.sweep_s
        rate = math.log(g.f1_hz / g.f0_hz) / g.sweep_s
        phase = 2.0 * math.pi * g.f0_hz * (math.expm1(rate * tau) / rate if rate else tau)
        return np.array([math.sin(phase), math.sin(phase - math.pi / 2.0)])

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """The profile's voltages at ``t``; the reference is ignored and the state only
        checked (a non-finite measurement raises ``NonFiniteOutput``, as for every law)."""
        state_floats(measured_state, self.name, t)
        s = self.shape(float(t))
        return ControlOutput(self._offset + self._amplitude * s, {"excitation": s.copy()})

    def describe(self) -> dict[str, Any]:
        """Settings for the recording metadata."""
        return {"name": self.name, **self.gains.as_dict()}
