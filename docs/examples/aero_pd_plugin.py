"""The closed-loop PD of a real Quanser AERO, as a plugin law (docs/validation.md).

The controller of the public log ``finn_aero_cl_nominal_pd`` (``../shared/data/aero/
PROVENANCE.md``; GitHub ``finnferdinand/orbital-stabilization-quanser-aero``, "Chapter 4"),
written from the equations there:

- QUARC's second-order low-pass filter on each encoder angle, wn = 50 rad/s, zeta = 0.8,
  forward Euler at the control period, initial value 0, giving the filtered angle q and
  rate q_dot; the output at step k depends on the encoder samples up to k - 1;
- a virtual acceleration per axis, v = -kp (q - q_ref) - kd q_dot (kp = 6, kd = 5);
- the author's model inversion: u~ = B^-1 (M v + C q_dot + D q_dot + g), then
  u = sign(u~) sqrt(|u~|), then saturation at +-24 V.

It ignores the twin's model (the constants are the author's) and the twin's rates (it
filters the angles itself). Use it without installing anything:

    PYTHONPATH=docs/examples heli2dof validate LOG.csv --controller aero_pd_plugin:AeroPD ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference, check_dt, checked_output, state_floats
from controllers.gains import Gains, gain
from controllers.model import HeliModel

# The author's constants (PROVENANCE.md), SI units.
ARM = 0.158                 #: dt, rotor arm, m
ME = 0.2                    #: me, mass of the offset, kg
DX = 0.016                  #: dx, centre-of-mass offset, m
G = 9.81                    #: m/s^2
K_OMEGA = 17.38             #: rotor speed per volt, rad/s/V
K_M_THETA = K_T_PSI = 1.26e-6
K_T_THETA = K_M_PSI = 1.08e-6
I_F_YZZ = 0.5 * 0.526 * 0.02**2
I_B_YY = 2 * (0.146 + 0.2) * 0.158**2 + 0.2 * 0.016**2 + (1 / 12) * 0.458 * 0.165**2
DAMPING = (0.0031, 0.0075)  #: D = diag(...), N m s/rad


@dataclass(frozen=True, eq=False)
class AeroPDGains(Gains):
    kp: Any = gain((6.0, 6.0), "pair", unit="1/s^2", doc="virtual-acceleration stiffness",
                   positive=True)
    kd: Any = gain((5.0, 5.0), "pair", unit="1/s", doc="virtual-acceleration damping",
                   nonnegative=True)
    filter_wn: float = gain(50.0, "float", unit="rad/s", doc="angle filter natural frequency",
                            positive=True)
    filter_zeta: float = gain(0.8, "float", unit="1", doc="angle filter damping ratio",
                              positive=True)
    v_max: float = gain(24.0, "float", unit="V", doc="saturation of the command",
                        positive=True)


class AeroPD:
    """PD with model inversion and QUARC's angle filter (a real AERO's lab controller)."""

    name = "aero-pd"
    label = "AERO PD (model inversion)"
    colour = "tab:cyan"
    gains_class = AeroPDGains

    def __init__(self, model: HeliModel, dt: float, **gains: Any) -> None:
        self.model, self.dt = model, check_dt(dt)
        self.gains = self.gains_class(**gains)
        self.reset()

    def reset(self) -> None:
        """Filter states (angle and rate per axis) back to 0."""
        self.q = np.zeros(2)
        self.q_dot = np.zeros(2)

    def voltages(self, q: np.ndarray, q_dot: np.ndarray,
                 q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u, u_cmd, v)`` from the filtered state: applied (saturated) and commanded
        voltages, and the virtual acceleration."""
        v = -self.gains.kp * (q - q_ref) - self.gains.kd * q_dot
        u, u_cmd = self.invert(q, q_dot, v)
        return u, u_cmd, v

    def invert(self, q: np.ndarray, q_dot: np.ndarray,
               v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u, u_cmd)``: the author's model inversion of the virtual acceleration ``v``
        at the filtered state, saturated and as commanded (the PID and finite-time laws of
        ``aero_pid_plugin.py`` share it)."""
        th, thd, psd = float(q[0]), float(q_dot[0]), float(q_dot[1])
        c, s = math.cos(th), math.sin(th)
        m = np.array([I_B_YY * v[0], (I_F_YZZ + I_B_YY * c * c) * v[1]])
        cq = np.array([I_B_YY * c * s * psd**2, -2 * I_B_YY * c * s * thd * psd])
        dq = np.array([DAMPING[0] * thd, DAMPING[1] * psd])
        g = np.array([DX * G * ME * s, 0.0])
        b = K_OMEGA**2 * ARM * np.array([[K_M_THETA, K_T_THETA], [-K_M_PSI * c, K_T_PSI * c]])
        u_sq = np.linalg.solve(b, m + cq + dq + g)
        u_cmd = np.sign(u_sq) * np.sqrt(np.abs(u_sq))
        lim = self.gains.v_max
        return np.clip(u_cmd, -lim, lim), u_cmd

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        th, ps, _, _ = state_floats(measured_state, self.name, t)
        u, u_cmd, v = self.voltages(self.q, self.q_dot, np.asarray(reference.y_d, float))
        self.filter_sample(th, ps)
        u = checked_output(self.name, t, u)
        return ControlOutput(u, {"v": v, "u_cmd": u_cmd})

    def filter_sample(self, theta: float, psi: float) -> None:
        """QUARC's filter takes this sample after the command (its output lags one
        sample)."""
        h, wn, zeta = self.dt, self.gains.filter_wn, self.gains.filter_zeta
        x = np.array((theta, psi))
        q_next = self.q + h * self.q_dot
        self.q_dot = self.q_dot + h * (wn * wn * (x - self.q) - 2 * zeta * wn * self.q_dot)
        self.q = q_next

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "dt": self.dt, **self.gains.as_dict()}
