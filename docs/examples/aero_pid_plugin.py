"""Two more laws of the same real Quanser AERO's lab, as plugins: PID and continuous finite time.

The log author's repository (GitHub ``finnferdinand/orbital-stabilization-quanser-aero``)
ran five laws on unit F (``../shared/data/aero/PROVENANCE.md``) with the same angle filter
and model inversion as the PD of ``aero_pd_plugin.py``; only the virtual acceleration ``v``
per axis differs. Written here from the equations of its "Chapter 3" controller functions
and the gains its "Chapter 4" experiment notes state (no code copied):

- **PID** (``AeroPID``; ``PIDController``): with the error e = q - q_ref and its rate e_dot
  (the filtered rate), sigma = e_dot + kappa e, and an integral state z with z' = sigma,

      v = -kappa (mu - kappa) e - mu e_dot - eta z,      0 < kappa < mu,

  gains kappa = 3, mu = 5, eta = 1 ("kappa = 3, rho = 5, eta = 1": its PD is the same law
  with eta = 0, i.e. v = -6 e - 5 e_dot, the PD of the log ``finn_aero_cl_nominal_pd``).
- **Continuous finite time** (``AeroFiniteTime``; ``ContinuousFiniteTimeController``):
  sigma = e_dot + kappa sig(e)^alpha with sig(x)^a = sign(x) |x|^a,
  mu = alpha kappa^(1/alpha) + rho, and

      v = alpha kappa^2 sig(e)^(2 alpha - 1) - mu sig(sigma)^((2 alpha - 1) / alpha),

  gains kappa = 1, alpha = 0.75, rho = 2.

What the source does not state, and is chosen here: z starts at 0 and is integrated by
forward Euler at the control period (the QUARC model's fixed step, 2 ms); both axes use the
same gains; the integral keeps running while the command saturates (no anti-windup is
mentioned). The project holds no closed-loop log of these two laws, so validate can run them
on the twin (docs/validation.md) but not compare them with the rig:

    PYTHONPATH=docs/examples heli2dof validate LOG.csv --controller aero_pid_plugin:AeroPID ...
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from aero_pd_plugin import AeroPD

from controllers.base import ControlOutput, Reference, checked_output, state_floats
from controllers.gains import Gains, gain


def _sig(x: np.ndarray, a: float) -> np.ndarray:
    """``sign(x) |x|^a``, elementwise."""
    return np.sign(x) * np.abs(x) ** a


@dataclass(frozen=True, eq=False)
class AeroPIDGains(Gains):
    kappa: Any = gain((3.0, 3.0), "pair", unit="1/s", doc="sigma = e_dot + kappa e",
                      positive=True)
    mu: Any = gain((5.0, 5.0), "pair", unit="1/s", doc="damping (> kappa)", positive=True)
    eta: Any = gain((1.0, 1.0), "pair", unit="1/s^3", doc="integral gain on z, z' = sigma",
                    nonnegative=True)
    filter_wn: float = gain(50.0, "float", unit="rad/s", doc="angle filter natural frequency",
                            positive=True)
    filter_zeta: float = gain(0.8, "float", unit="1", doc="angle filter damping ratio",
                              positive=True)
    v_max: float = gain(24.0, "float", unit="V", doc="saturation of the command",
                        positive=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if np.any(np.asarray(self.kappa) >= np.asarray(self.mu)):
            raise ValueError(f"kappa must be < mu on each axis, got kappa {list(self.kappa)}, "
                             f"mu {list(self.mu)}")


@dataclass(frozen=True, eq=False)
class AeroFiniteTimeGains(Gains):
    kappa: Any = gain((1.0, 1.0), "pair", unit="1", doc="sigma = e_dot + kappa sig(e)^alpha",
                      positive=True)
    alpha: float = gain(0.75, "float", unit="1", doc="homogeneity exponent, in (0.5, 1)",
                        positive=True)
    rho: Any = gain((2.0, 2.0), "pair", unit="1", doc="mu = alpha kappa^(1/alpha) + rho",
                    positive=True)
    filter_wn: float = gain(50.0, "float", unit="rad/s", doc="angle filter natural frequency",
                            positive=True)
    filter_zeta: float = gain(0.8, "float", unit="1", doc="angle filter damping ratio",
                              positive=True)
    v_max: float = gain(24.0, "float", unit="V", doc="saturation of the command",
                        positive=True)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.5 < self.alpha < 1.0:
            raise ValueError(f"alpha must lie in (0.5, 1), got {self.alpha}")


class AeroPID(AeroPD):
    """The author's PID (virtual acceleration with an integral of sigma), then the PD's
    model inversion, saturation and angle filter."""

    name = "aero-pid"
    label = "AERO PID (model inversion)"
    colour = "tab:olive"
    gains_class = AeroPIDGains

    def reset(self) -> None:
        """Filter and integral states back to 0."""
        super().reset()
        self.z = np.zeros(2)

    def virtual(self, e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
        g = self.gains
        kappa, mu, eta = (np.asarray(x, float) for x in (g.kappa, g.mu, g.eta))
        v = -kappa * (mu - kappa) * e - mu * e_dot - eta * self.z
        self.z = self.z + self.dt * (e_dot + kappa * e)
        return v

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        th, ps, _, _ = state_floats(measured_state, self.name, t)
        e = self.q - np.asarray(reference.y_d, float)
        v = self.virtual(e, self.q_dot.copy())
        u, u_cmd = self.invert(self.q, self.q_dot, v)
        self.filter_sample(th, ps)
        u = checked_output(self.name, t, u)
        return ControlOutput(u, {"v": v, "u_cmd": u_cmd})


class AeroFiniteTime(AeroPID):
    """The author's continuous finite-time law, then the PD's model inversion, saturation
    and angle filter."""

    name = "aero-finite-time"
    label = "AERO continuous finite time (model inversion)"
    colour = "tab:purple"
    gains_class = AeroFiniteTimeGains

    def virtual(self, e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
        g = self.gains
        kappa, rho, a = np.asarray(g.kappa, float), np.asarray(g.rho, float), g.alpha
        sigma = e_dot + kappa * _sig(e, a)
        mu = a * kappa ** (1.0 / a) + rho
        return a * kappa**2 * _sig(e, 2 * a - 1) - mu * _sig(sigma, (2 * a - 1) / a)
