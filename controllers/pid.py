r"""Per-axis PID with gravity feed-forward and anti-windup: the simplest lab baseline.

Not in Zhao et al. (2023); it acts on their model (4)-(7). Per axis i (0 = pitch, 1 = yaw),
with ``e = y_d - x1`` (rad)::

    P = kp e,   D = -kd x1_dot                    (derivative on measurement: no kick)
    I = clip(I + ki e dt, -I_max, +I_max)          (forward Euler; I_max = 5 V, Quanser's clamp)
    w = P + I + D                                  (axis "volts", on tau)
    tau = Dm w + [gravity_voltage(theta_d), 0]     (Dm = K^-1 diag(K) if decouple, else I)
    u_d = clip(tau / kappa, -V_max, +V_max)        (output saturation, optional)

``Dm`` removes the cross-coupling of the thrust gains so that axis i sees only
``K_ii`` (``M Dm = diag(Kpp/a1, Kyy/b1)``); with ``decouple=False`` each voltage drives its
own axis only (pitch PID -> Vp, yaw PID -> Vy).

Anti-windup: the integral contribution is clamped at ``+-integral_limit`` (5 V, Quanser's)
and, while an output channel ``j`` saturates, axis ``i`` does not integrate if doing so
would push channel ``j`` further into saturation (conditional integration:
``sign(excess_j) Dm[j, i] ki e_i > 0``). ``anti_windup=False`` disables both (for
comparison).

Default gains (when ``kp, ki, kd`` are ``None``): pole placement of a triple pole at
``-bandwidth`` on the linearised axis ``x_ddot = -d x_dot + b w`` with ``b = K_ii / J_i``,
``d = D_i / J_i`` (``J = [Jp + m L^2, Jy + m L^2]`` at theta = 0) of the nominal model:
``kd = (3 w - d)/b`` (clipped at 0), ``kp = 3 w^2 / b``, ``ki = w^3 / b``. No physical number
is stored here; all come from the :class:`~controllers.model.HeliModel`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import DiagnosticsLayout, as_pair, check_dt, json_ready
from controllers.gains import Gains, gain
from controllers.model import HeliModel
from controllers.stepping import Ops, SteppedLaw

__all__ = ["PAPER_TUNED_GAINS", "PIDController", "PIDGains", "pole_placement_gains"]

log = logging.getLogger(__name__)


#: Diagnostics of :meth:`PIDController.compute`, in packing order.
DIAGNOSTICS = DiagnosticsLayout([("e", 2), ("p", 2), ("i", 2), ("d", 2), ("saturated", 2)])

QUANSER_INTEGRAL_LIMIT = 5.0
"""Clamp of the integral contribution, V (Quanser 2-DOF Helicopter lab PID)."""

#: Gain set ``paper-tuned``: the pole magnitudes found by ``heli2dof tune --controller pid
#: --params paper --perturb 0.2 --n 16 --duration 25 --trials 30`` (seed 0; trial 27 of 30,
#: p95 peak error 0.87 deg over the 16 drawn rigs, no breach), rounded to 3 digits. The
#: default, 5 rad/s on both axes, is too slow for the paper's reference (it breaches yaw).
PAPER_TUNED_GAINS: dict[str, tuple[float, float]] = {"bandwidth": (17.7, 29.4)}


def pole_placement_gains(model: HeliModel, bandwidth: Any = (5.0, 5.0)
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(kp, ki, kd)`` per axis for a triple closed-loop pole at ``-bandwidth`` (rad/s).

    Units: kp V/rad, ki V/(rad s), kd V s/rad (on tau).
    """
    w = as_pair(bandwidth, "bandwidth")
    inertia = np.array([model.a1, model.b1(0.0)])
    b = np.diag(model.K) / inertia
    d = np.array([model.Dp, model.Dy]) / inertia
    kd = (3.0 * w - d) / b
    if np.any(kd < 0):
        log.warning("bandwidth %s below the open-loop damping %s: kd clipped at 0", w, d)
        kd = np.maximum(kd, 0.0)
    return 3.0 * w**2 / b, w**3 / b, kd


@dataclass(frozen=True, eq=False)
class PIDGains(Gains):
    """Gains and options of the per-axis PID (see the module docstring).

    Attributes
    ----------
    kp, ki, kd
        Gains per axis (V/rad, V/(rad s), V s/rad); ``None`` = pole placement.
    bandwidth
        Closed-loop pole magnitude for the default gains, rad/s.
    integral_limit
        Clamp of the integral contribution, V.
    voltage_limits
        ``[Vp_max, Vy_max]`` output saturation of ``u_d``, V; ``None`` or ``inf`` = none
        (``None`` entries of a recorded pair mean ``inf``).
    decouple
        Invert the thrust-gain coupling (see module docstring).
    gravity_feedforward
        Add ``gravity_voltage(theta_d)`` on pitch.
    anti_windup
        Clamp and conditional integration on (default) or off.
    """

    kp: Any = gain(None, "pair", unit="V/rad", doc="proportional gain (none = poles)",
                   optional=True)
    ki: Any = gain(None, "pair", unit="V/(rad s)", doc="integral gain (none = poles)",
                   optional=True)
    kd: Any = gain(None, "pair", unit="V s/rad", doc="derivative gain (none = poles)",
                   optional=True)
    bandwidth: Any = gain((5.0, 5.0), "pair", unit="rad/s",
                          doc="pole magnitude of the default gains", positive=True)
    integral_limit: float = gain(QUANSER_INTEGRAL_LIMIT, "float", unit="V",
                                 doc="clamp of the integral contribution", positive=True)
    voltage_limits: Any = gain(None, "pair", unit="V", doc="output saturation (none = off)",
                               optional=True, positive=True, allow_inf=True)
    decouple: bool = gain(True, "bool", doc="invert the thrust-gain coupling")
    gravity_feedforward: bool = gain(True, "bool", doc="gravity feed-forward on pitch")
    anti_windup: bool = gain(True, "bool", doc="integral clamp and conditional integration")

    def __post_init__(self) -> None:
        v = self.voltage_limits
        if isinstance(v, (list, tuple)) and any(e is None for e in v):
            object.__setattr__(self, "voltage_limits",
                               [math.inf if e is None else e for e in v])
        super().__post_init__()


class PIDController(SteppedLaw):
    """Per-axis PID (see module docstring).

    Parameters
    ----------
    model
        Nominal model (gravity feed-forward, decoupling, default gains).
    dt
        Control period, s.
    **gains
        Fields of :class:`PIDGains` (``kp``, ``ki``, ``kd``, ``bandwidth``,
        ``integral_limit``, ``voltage_limits``, ``decouple``, ``gravity_feedforward``,
        ``anti_windup``); an unknown keyword raises ``TypeError``.
    """

    name = "pid"
    DIAGNOSTICS = DIAGNOSTICS
    state_fields = ("i_pitch", "i_yaw")

    def __init__(self, model: HeliModel, dt: float, **gains: Any) -> None:
        self.model = model
        self.dt = check_dt(dt)
        g = self.gains = PIDGains(**gains)
        dkp, dki, dkd = pole_placement_gains(model, g.bandwidth)
        self.bandwidth = g.bandwidth
        self.kp = dkp if g.kp is None else g.kp
        self.ki = dki if g.ki is None else g.ki
        self.kd = dkd if g.kd is None else g.kd
        self.integral_limit = g.integral_limit
        self.voltage_limits = (np.full(2, np.inf) if g.voltage_limits is None
                               else g.voltage_limits)
        self.decouple = g.decouple
        self.gravity_feedforward = g.gravity_feedforward
        self.anti_windup = g.anti_windup
        k = model.K
        #: Dm of the module docstring (K^-1 diag(K), or I without decoupling), 1
        self.decoupling = (np.linalg.solve(k, np.diag(np.diag(k))) if self.decouple
                           else np.eye(2))
        # The step's constants as Python floats, read once.
        self._k = (*self.kp.tolist(), *self.ki.tolist(), *self.kd.tolist(),
                   *self.decoupling.ravel().tolist(), *self.voltage_limits.tolist(),
                   float(self.integral_limit), self.dt, model.kappa)
        self.reset()

    #: The integral contributions [pitch, yaw], V (a copy of the memory)
    integral = SteppedLaw.memory

    def step(self, ops: Ops, th: Any, ps: Any, thd: Any, psd: Any, ydp: Any, ydy: Any,
             vdp: Any, vdy: Any, adp: Any, ady: Any, state: tuple[Any, ...]
             ) -> tuple[Any, Any, tuple[Any, ...], tuple[Any, ...]]:
        """The law of the module docstring on floats or (N,) columns
        (:mod:`controllers.stepping`); ``state`` is the integral contributions (V)."""
        (kp0, kp1, ki0, ki1, kd0, kd1, d00, d01, d10, d11, vp, vy, lim, dt,
         kappa) = self._k
        i0, i1 = state
        e0, e1 = ydp - th, ydy - ps
        p0, p1 = kp0 * e0, kp1 * e1
        dd0, dd1 = -kd0 * thd, -kd1 * psd
        w0, w1 = p0 + i0 + dd0, p1 + i1 + dd1
        tau0, tau1 = d00 * w0 + d01 * w1, d10 * w0 + d11 * w1
        if self.gravity_feedforward:
            tau0 = tau0 + self.model.gravity_voltage(ydp, cos=ops.cos)
        r0, r1 = tau0 / kappa, tau1 / kappa
        u0, u1 = ops.clip(r0, -vp, vp), ops.clip(r1, -vy, vy)
        x0, x1 = r0 - u0, r1 - u1                 # excess: nonzero where saturated
        st0, st1 = ki0 * e0 * dt, ki1 * e1 * dt
        if self.anti_windup:
            # Block axis i if integrating pushes a saturated channel j further out.
            g0, g1 = ops.sign(x0), ops.sign(x1)
            st0 = ops.where((g0 * d00 * st0 > 0) | (g1 * d10 * st0 > 0), 0.0, st0)
            st1 = ops.where((g0 * d01 * st1 > 0) | (g1 * d11 * st1 > 0), 0.0, st1)
            i0, i1 = ops.clip(i0 + st0, -lim, lim), ops.clip(i1 + st1, -lim, lim)
        else:
            i0, i1 = i0 + st0, i1 + st1
        diag = (e0, e1, p0, p1, i0, i1, dd0, dd1, x0 != 0, x1 != 0)
        return u0, u1, diag, (i0, i1)

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({
            "name": self.name, "dt": self.dt, "kp": self.kp, "ki": self.ki, "kd": self.kd,
            "bandwidth": self.bandwidth, "integral_limit": self.integral_limit,
            "voltage_limits": [float(v) if np.isfinite(v) else None
                               for v in self.voltage_limits],
            "decouple": self.decouple, "gravity_feedforward": self.gravity_feedforward,
            "anti_windup": self.anti_windup})
