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

import math
from typing import Any

import numpy as np

from controllers.base import (
    ControlOutput,
    DiagnosticsLayout,
    PackedDiagnostics,
    Reference,
    as_pair,
    check_dt,
    json_ready,
    pair_floats,
    state_floats,
)
from controllers.errors import NonFiniteOutput
from controllers.model import HeliModel, model_terms, solve2

__all__ = ["SlidingModeController"]

#: Diagnostics of :meth:`SlidingModeController.compute`, in packing order.
DIAGNOSTICS = DiagnosticsLayout([("e", 2), ("e_dot", 2), ("s", 2), ("tau_cmd", 2)])


def _sign(x: float) -> float:
    """``np.sign`` of one float (NaN stays NaN)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x * 0.0)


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
        self._tau_prev = (0.0, 0.0)   # tau_cmd of the previous step, V
        self._offset = (0.0, 0.0)     # backlash-inverse offset in use, V

    def reset(self) -> None:
        """Forget the previous command (backlash-inverse direction memory)."""
        self._tau_prev = (0.0, 0.0)
        self._offset = (0.0, 0.0)

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step; diagnostics ``e, e_dot, s`` (2 each, rad, rad/s, rad/s), ``tau_cmd`` (V).

        Scalar per-axis arithmetic with the 2x2 solve in closed form (Cramer's rule): the
        same law as ``np.linalg.solve(M, accel)`` without the small-array numpy calls.
        """
        th, ps, thd, psd = state_floats(measured_state, self.name, t)
        ydp, ydy = pair_floats(reference.y_d)
        vdp, vdy = pair_floats(reference.yd_dot)
        adp, ady = pair_floats(reference.yd_ddot)
        lp, ly = self.surface_gain.tolist()
        kp, ky = self.switching_gain.tolist()
        e0, e1 = th - ydp, ps - ydy
        ed0, ed1 = thd - vdp, psd - vdy
        s0, s1 = ed0 + lp * e0, ed1 + ly * e1
        phi = self.boundary_layer
        if phi > 0.0:
            sw0, sw1 = min(max(s0 / phi, -1.0), 1.0), min(max(s1 / phi, -1.0), 1.0)
        else:
            sw0, sw1 = _sign(s0), _sign(s1)
        m = self.model
        (f0, f1), (m00, m01, m10, m11) = model_terms(m, th, thd, psd)
        a0 = adp - lp * ed0 - f0 - kp * sw0
        a1 = ady - ly * ed1 - f1 - ky * sw1
        tc0, tc1 = solve2(m00, m01, m10, m11, a0, a1)
        u0, u1 = tc0 / m.kappa, tc1 / m.kappa
        if self.backlash_inverse:
            p0, p1 = self._tau_prev
            o0, o1 = self._offset
            o0 = m.B1 if tc0 > p0 else (m.B2 if tc0 < p0 else o0)
            o1 = m.B1 if tc1 > p1 else (m.B2 if tc1 < p1 else o1)
            self._offset = (o0, o1)
            u0, u1 = u0 + o0, u1 + o1
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise NonFiniteOutput(self.name, "u_d", t)
        self._tau_prev = (tc0, tc1)
        return ControlOutput(np.array((u0, u1)), PackedDiagnostics(DIAGNOSTICS, np.array(
            (e0, e1, ed0, ed1, s0, s1, tc0, tc1))))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({
            "name": self.name, "dt": self.dt, "surface_gain": self.surface_gain,
            "switching_gain": self.switching_gain, "boundary_layer": self.boundary_layer,
            "backlash_inverse": self.backlash_inverse,
            "law": "u_d = M^-1 (yd_ddot - Lambda e_dot - F - K sgn(s)) / kappa, s = e_dot + "
                   "Lambda e",
        })
