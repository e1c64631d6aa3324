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

from dataclasses import dataclass
from typing import Any

from controllers.base import DiagnosticsLayout, check_dt, json_ready
from controllers.gains import Gains, gain
from controllers.model import HeliModel, model_terms, solve2
from controllers.stepping import Ops, SteppedLaw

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


def sliding_mode(g: SMCGains, model: HeliModel, th: Any, ps: Any, thd: Any, psd: Any,
                 ydp: Any, ydy: Any, vdp: Any, vdy: Any, adp: Any, ady: Any, ops: Ops
                 ) -> tuple[Any, ...]:
    """The law of the module docstring per axis: ``(e0, e1, e_dot0, e_dot1, s0, s1, tau0,
    tau1)`` (rad, rad/s, rad/s, V: ``tau_cmd`` before ``/ kappa`` and any backlash inverse).

    The states and reference values are floats, or (N,) arrays for the batched form, with
    the matching ``ops`` of :mod:`controllers.stepping`.
    """
    lp, ly = g.surface_gain.tolist()
    kp, ky = g.switching_gain.tolist()
    e0, e1 = th - ydp, ps - ydy
    ed0, ed1 = thd - vdp, psd - vdy
    s0, s1 = ed0 + lp * e0, ed1 + ly * e1
    phi = g.boundary_layer
    if phi > 0.0:
        sw0, sw1 = ops.clip(s0 / phi, -1.0, 1.0), ops.clip(s1 / phi, -1.0, 1.0)
    else:
        sw0, sw1 = ops.sign(s0), ops.sign(s1)
    (f0, f1), (m00, m01, m10, m11) = model_terms(model, th, thd, psd)
    a0 = adp - lp * ed0 - f0 - kp * sw0
    a1 = ady - ly * ed1 - f1 - ky * sw1
    tc0, tc1 = solve2(m00, m01, m10, m11, a0, a1)
    return e0, e1, ed0, ed1, s0, s1, tc0, tc1


class SlidingModeController(SteppedLaw):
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
    DIAGNOSTICS = DIAGNOSTICS
    #: tau_cmd of the previous step and the backlash-inverse offset in use, V, per axis
    state_fields = ("tau_prev_pitch", "tau_prev_yaw", "offset_pitch", "offset_yaw")

    def __init__(self, model: HeliModel, dt: float, **gains: Any) -> None:
        self.model = model
        self.dt = check_dt(dt)
        self.gains = SMCGains(**gains)
        self.reset()

    def step(self, ops: Ops, th: Any, ps: Any, thd: Any, psd: Any, ydp: Any, ydy: Any,
             vdp: Any, vdy: Any, adp: Any, ady: Any, state: tuple[Any, ...]
             ) -> tuple[Any, Any, tuple[Any, ...], tuple[Any, ...]]:
        """:func:`sliding_mode`, ``u_d = tau_cmd / kappa`` and the optional backlash inverse
        on floats or (N,) columns (:mod:`controllers.stepping`). Diagnostics ``e, e_dot, s``
        (2 each, rad, rad/s, rad/s), ``tau_cmd`` (V); the 2x2 solve in closed form (Cramer's
        rule), the same law as ``np.linalg.solve(M, accel)``."""
        p0, p1, o0, o1 = state
        e0, e1, ed0, ed1, s0, s1, tc0, tc1 = sliding_mode(
            self.gains, self.model, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, ops)
        m = self.model
        u0, u1 = tc0 / m.kappa, tc1 / m.kappa
        if self.gains.backlash_inverse:
            o0 = ops.where(tc0 > p0, m.B1, ops.where(tc0 < p0, m.B2, o0))
            o1 = ops.where(tc1 > p1, m.B1, ops.where(tc1 < p1, m.B2, o1))
            u0, u1 = u0 + o0, u1 + o1
        return u0, u1, (e0, e1, ed0, ed1, s0, s1, tc0, tc1), (tc0, tc1, o0, o1)

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({
            "name": self.name, "dt": self.dt, **self.gains.as_dict(),
            "law": "u_d = M^-1 (yd_ddot - Lambda e_dot - F - K sgn(s)) / kappa, s = e_dot + "
                   "Lambda e",
        })
