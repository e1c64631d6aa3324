r"""Textbook sliding-mode tracking controller: the SMC baseline of Zhao et al. (2023).

The paper compares ANNIBOCC with an SMC (Figs. 5-7 simulated, 11-13 on the rig) but does not
specify it. This is the textbook first-order design on the model (6)-(7), with the sign()
switching term that makes it chatter (the behaviour of the paper's Figs. 6-7 and 12-13).

Design
------
Per axis, with ``e = x1 - y_d`` (rad)::

    s = e_dot + Lambda e                                        (sliding surface, rad/s)
    tau_cmd = M(x1)^-1 (yd_ddot - Lambda e_dot - F(x1, x2) - K sgn(s))
    u_d = tau_cmd / kappa  (+ optional backlash-inverse offset)

On the nominal model ``s_dot = -K sgn(s)`` (plus the backlash error D(u_d) of eqs. 2-3 and
model mismatch), so ``s`` reaches 0 in ``|s(0)|/K`` and stays there while ``K`` exceeds the
matched disturbance: ``K > |M D(u_d)|``. The backlash is *not* inverted by default: each
sign switch moves ``u_d`` by ``2 |M^-1 K| / kappa``, far more than the dead band
``B1 - B2``, so the switching term itself crosses the backlash (at the price of chatter).
``backlash_inverse=True`` adds ``B1`` while ``tau_cmd`` rises and ``B2`` while it falls
(eq. 1 inverted with the nominal offsets).

``boundary_layer = phi > 0`` replaces ``sgn(s)`` by ``sat(s / phi)`` (continuous, no chatter
inside the layer); default 0 = pure sign.

Default gains ``Lambda = diag(10, 10)`` 1/s and ``K = diag(5, 5)`` rad/s^2: for the paper's
reference from rest (``s(0) = -yd_dot(0)``, up to 0.35 rad/s on yaw) reaching takes < 0.07 s
and the peak error stays ~0.01 rad; ``K`` is ~10x the worst matched backlash disturbance
``|M kappa B|`` of the ``paper`` preset. Checked in ``tests/test_controllers_closed_loop.py``
(numpy plant with the play operator of eq. 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import (
    ControlOutput,
    Reference,
    as_pair,
    as_state,
    check_dt,
    checked_output,
    json_ready,
)
from controllers.model import HeliModel

__all__ = ["SlidingModeController"]


class SlidingModeController:
    """Sliding-mode tracking controller (see module docstring).

    Parameters
    ----------
    model
        Nominal model (F, M, kappa, B1, B2).
    dt
        Control period, s.
    surface_gain
        Lambda, per axis (scalar, pair or diagonal 2x2), 1/s.
    switching_gain
        K, per axis, rad/s^2.
    boundary_layer
        phi, rad/s; 0 = pure ``sign`` (default).
    backlash_inverse
        Add the nominal backlash offsets B1/B2 according to the direction of ``tau_cmd``.
    """

    name = "smc"

    def __init__(self, model: HeliModel, dt: float, *, surface_gain: Any = (10.0, 10.0),
                 switching_gain: Any = (5.0, 5.0), boundary_layer: float = 0.0,
                 backlash_inverse: bool = False) -> None:
        self.model = model
        self.dt = check_dt(dt)
        self.surface_gain = as_pair(surface_gain, "surface_gain")
        self.switching_gain = as_pair(switching_gain, "switching_gain")
        if np.any(self.surface_gain <= 0) or np.any(self.switching_gain <= 0):
            raise ValueError("surface_gain and switching_gain must be positive")
        if not float(boundary_layer) >= 0:
            raise ValueError(f"boundary_layer must be >= 0, got {boundary_layer!r}")
        self.boundary_layer = float(boundary_layer)
        self.backlash_inverse = bool(backlash_inverse)
        self._tau_prev = np.zeros(2)
        self._offset = np.zeros(2)

    def reset(self) -> None:
        """Forget the previous command (backlash-inverse direction memory)."""
        self._tau_prev[...] = 0.0
        self._offset[...] = 0.0

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step; diagnostics ``e, e_dot, s`` (2 each, rad, rad/s, rad/s), ``tau_cmd`` (V)."""
        x = as_state(measured_state, self.name, t)
        x1, x2 = x[:2], x[2:]
        e = x1 - reference.y_d
        e_dot = x2 - reference.yd_dot
        lam = self.surface_gain
        s = e_dot + lam * e
        if self.boundary_layer > 0.0:
            switch = np.clip(s / self.boundary_layer, -1.0, 1.0)
        else:
            switch = np.sign(s)
        m = self.model
        accel = reference.yd_ddot - lam * e_dot - m.F(x1, x2) - self.switching_gain * switch
        tau_cmd = np.linalg.solve(m.M(x1), accel)
        u_d = tau_cmd / m.kappa
        if self.backlash_inverse:
            rising = tau_cmd > self._tau_prev
            falling = tau_cmd < self._tau_prev
            self._offset = np.where(rising, m.B1, np.where(falling, m.B2, self._offset))
            u_d = u_d + self._offset
        checked_output(self.name, t, u_d)
        self._tau_prev[...] = tau_cmd
        return ControlOutput(u_d, {"e": e, "e_dot": e_dot, "s": s, "tau_cmd": tau_cmd})

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({
            "name": self.name, "dt": self.dt, "surface_gain": self.surface_gain,
            "switching_gain": self.switching_gain, "boundary_layer": self.boundary_layer,
            "backlash_inverse": self.backlash_inverse,
            "law": "u_d = M^-1 (yd_ddot - Lambda e_dot - F - K sgn(s)) / kappa, s = e_dot + "
                   "Lambda e",
        })
