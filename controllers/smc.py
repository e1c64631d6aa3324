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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import (
    ControlOutput,
    DiagnosticsLayout,
    PackedDiagnostics,
    Reference,
    check_dt,
    json_ready,
    pair_floats,
    sign,
    state_floats,
)
from controllers.errors import NonFiniteOutput
from controllers.gains import Gains, gain
from controllers.model import HeliModel, model_terms, solve2

__all__ = ["SlidingModeController", "SMCGains", "sliding_mode"]

#: Diagnostics of :meth:`SlidingModeController.compute`, in packing order.
DIAGNOSTICS = DiagnosticsLayout([("e", 2), ("e_dot", 2), ("s", 2), ("tau_cmd", 2)])



@dataclass(frozen=True, eq=False)
class SMCGains(Gains):
    """Gains of the sliding-mode controller (defaults: see the module docstring).

    Attributes
    ----------
    surface_gain
        Lambda, per axis (scalar, pair or diagonal 2x2), 1/s.
    switching_gain
        K, per axis, rad/s^2.
    boundary_layer
        phi, rad/s; 0 = pure ``sign`` (default).
    backlash_inverse
        Add the nominal backlash offsets B1/B2 according to the direction of ``tau_cmd``.
    """

    surface_gain: Any = gain((10.0, 10.0), "pair", unit="1/s", doc="sliding surface Lambda",
                             positive=True)
    switching_gain: Any = gain((5.0, 5.0), "pair", unit="rad/s^2", doc="switching gain K",
                               positive=True)
    boundary_layer: float = gain(0.0, "float", unit="rad/s",
                                 doc="boundary layer phi (0 = pure sign)", nonnegative=True)
    backlash_inverse: bool = gain(False, "bool", doc="add the nominal backlash offsets")


def _saturate(x: float) -> float:
    """``x`` clipped to [-1, 1] (one Python float)."""
    return min(max(x, -1.0), 1.0)


def sliding_mode(g: SMCGains, model: HeliModel, th: Any, ps: Any, thd: Any, psd: Any,
                 ydp: Any, ydy: Any, vdp: Any, vdy: Any, adp: Any, ady: Any, *,
                 saturate: Callable[[Any], Any], signum: Callable[[Any], Any]
                 ) -> tuple[Any, ...]:
    """The law of the module docstring per axis: ``(e0, e1, e_dot0, e_dot1, s0, s1, tau0,
    tau1)`` (rad, rad/s, rad/s, V: ``tau_cmd`` before ``/ kappa`` and any backlash inverse).

    The states and reference values are floats, or (N,) arrays for the batched form;
    ``saturate`` (clip to [-1, 1]) and ``signum`` are the matching float or numpy functions.
    """
    lp, ly = g.surface_gain.tolist()
    kp, ky = g.switching_gain.tolist()
    e0, e1 = th - ydp, ps - ydy
    ed0, ed1 = thd - vdp, psd - vdy
    s0, s1 = ed0 + lp * e0, ed1 + ly * e1
    phi = g.boundary_layer
    if phi > 0.0:
        sw0, sw1 = saturate(s0 / phi), saturate(s1 / phi)
    else:
        sw0, sw1 = signum(s0), signum(s1)
    (f0, f1), (m00, m01, m10, m11) = model_terms(model, th, thd, psd)
    a0 = adp - lp * ed0 - f0 - kp * sw0
    a1 = ady - ly * ed1 - f1 - ky * sw1
    tc0, tc1 = solve2(m00, m01, m10, m11, a0, a1)
    return e0, e1, ed0, ed1, s0, s1, tc0, tc1


class SlidingModeController:
    """Sliding-mode tracking controller (see module docstring).

    Parameters
    ----------
    model
        Nominal model (F, M, kappa, B1, B2).
    dt
        Control period, s.
    **gains
        Fields of :class:`SMCGains` (``surface_gain``, ``switching_gain``,
        ``boundary_layer``, ``backlash_inverse``); an unknown keyword raises ``TypeError``.
    """

    name = "smc"

    def __init__(self, model: HeliModel, dt: float, **gains: Any) -> None:
        self.model = model
        self.dt = check_dt(dt)
        self.gains = SMCGains(**gains)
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
        g = self.gains
        e0, e1, ed0, ed1, s0, s1, tc0, tc1 = sliding_mode(
            g, self.model, th, ps, thd, psd, *pair_floats(reference.y_d),
            *pair_floats(reference.yd_dot), *pair_floats(reference.yd_ddot),
            saturate=_saturate, signum=sign)
        m = self.model
        u0, u1 = tc0 / m.kappa, tc1 / m.kappa
        if g.backlash_inverse:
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
            "name": self.name, "dt": self.dt, **self.gains.as_dict(),
            "law": "u_d = M^-1 (yd_ddot - Lambda e_dot - F - K sgn(s)) / kappa, s = e_dot + "
                   "Lambda e",
        })
