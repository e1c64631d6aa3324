"""Nominal rigid-body model of the 2-DOF helicopter, eqs. (4)-(11) of Zhao et al. (2023).

This is the controller's *belief* about the plant. It is pure numpy so that a lab PC
without MuJoCo can run every controller. The twin builds one from its parameter set
(``twin.plant.params.HeliParams.model()``); a controller may be given a different one, which
is the "uncertain" of the paper's title (eq. 12: F + dF, M + dM).

State convention: x1 = [theta, psi] (rad), x2 = [theta_dot, psi_dot] (rad/s),
tau = [Vp, Vy] (V, after backlash).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.parameters import ParameterError, Rule, check_fields, field_table, param

__all__ = ["HeliModel", "model_terms", "solve2"]


_PLANT, _BACKLASH = "plant", "backlash"
_POS, _NONNEG, _NEG = Rule(">", 0.0), Rule(">=", 0.0), Rule("<", 0.0)


@dataclass(frozen=True, kw_only=True)
class HeliModel:
    """Parameters of eqs. (4)-(5) and of the backlash (1).

    Each field is declared once, with its unit, meaning and rule
    (:func:`controllers.parameters.param`); ``twin.plant.params.HeliParams`` extends this
    class with the rig's limits, sensors and timing. Construction validates every field
    and raises :class:`~controllers.parameters.ParameterError` naming the field and rule.
    The table of fields:

"""

    Jp: float = param(section=_PLANT, unit="kg m^2", rule=_POS, ref="eq. 4", uncertain=True,
                      doc="moment of inertia about the pitch axis")
    Jy: float = param(section=_PLANT, unit="kg m^2", rule=_POS, ref="eq. 5", uncertain=True,
                      doc="moment of inertia about the yaw axis")
    Dp: float = param(section=_PLANT, unit="N m s/rad", rule=_NONNEG, ref="eq. 4",
                      uncertain=True, doc="viscous friction about the pitch axis")
    Dy: float = param(section=_PLANT, unit="N m s/rad", rule=_NONNEG, ref="eq. 5",
                      uncertain=True, doc="viscous friction about the yaw axis")
    Kpp: float = param(section=_PLANT, unit="N m/V", ref="eq. 4", uncertain=True,
                       doc="torque of Vp on pitch")
    Kpy: float = param(section=_PLANT, unit="N m/V", ref="eq. 4", uncertain=True,
                       doc="torque of Vy on pitch")
    Kyp: float = param(section=_PLANT, unit="N m/V", ref="eq. 5", uncertain=True,
                       doc="torque of Vp on yaw")
    Kyy: float = param(section=_PLANT, unit="N m/V", ref="eq. 5", uncertain=True,
                       doc="torque of Vy on yaw")
    L: float = param(section=_PLANT, unit="m", rule=_POS, ref="eq. 4", uncertain=True,
                     doc="centre-of-mass distance from the pivot")
    m: float = param(section=_PLANT, unit="kg", rule=_POS, ref="eq. 4", uncertain=True,
                     doc="moving mass")
    g: float = param(section=_PLANT, unit="m/s^2", rule=_NONNEG, ref="eq. 4", default=9.81,
                     doc="gravitational acceleration (standard gravity)")
    kappa: float = param(section=_BACKLASH, unit="1", rule=_POS, ref="eq. 1", default=0.8,
                         doc="backlash slope")
    B1: float = param(section=_BACKLASH, unit="V", rule=_POS, ref="eq. 1", default=0.2,
                      doc="backlash offset of the rising line")
    B2: float = param(section=_BACKLASH, unit="V", rule=_NEG, ref="eq. 1", default=-0.25,
                      doc="backlash offset of the falling line")

    def __post_init__(self) -> None:
        check_fields(self)
        if abs(self.Kpp * self.Kyy - self.Kpy * self.Kyp) < 1e-15:
            raise ParameterError(
                "fields 'Kpp, Kpy, Kyp, Kyy': the thrust-gain matrix is singular")

    @property
    def a1(self) -> float:
        """Pitch inertia ``Jp + m L^2`` of eq. (8), kg m^2."""
        return self.Jp + self.m * self.L**2

    @property
    def K(self) -> np.ndarray:
        """Thrust-gain matrix [[Kpp, Kpy], [Kyp, Kyy]], N m/V."""
        return np.array([[self.Kpp, self.Kpy], [self.Kyp, self.Kyy]])

    def b1(self, theta: float) -> float:
        """Yaw inertia ``Jy + m L^2 cos^2(theta)`` of eq. (10), kg m^2."""
        return self.Jy + self.m * self.L**2 * np.cos(theta) ** 2

    def F(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        """Drift term F(x1, x2) = [a2/a1, b2/b1] of eq. (7), rad/s^2."""
        theta = x1[0]
        dth, dps = x2[0], x2[1]
        s, c = np.sin(theta), np.cos(theta)
        mL2 = self.m * self.L**2
        a2 = -self.m * self.g * self.L * c - self.Dp * dth - mL2 * dps**2 * s * c
        b2 = -self.Dy * dps + 2.0 * mL2 * dps * dth * s * c
        return np.array([a2 / self.a1, b2 / self.b1(theta)])

    def M(self, x1: np.ndarray) -> np.ndarray:
        """Input matrix M(x1) of eq. (7), rad/s^2 per V."""
        b1 = self.b1(x1[0])
        return np.array(
            [[self.Kpp / self.a1, self.Kpy / self.a1], [self.Kyp / b1, self.Kyy / b1]]
        )

    def accel(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Right-hand side of eq. (6): x2_dot = F + M tau, rad/s^2."""
        return self.F(x1, x2) + self.M(x1) @ np.asarray(tau, dtype=float)

    def gravity_voltage(self, theta: float) -> float:
        """Pitch voltage that holds ``theta`` against gravity, ``m g L cos(theta) / Kpp``, V."""
        return self.m * self.g * self.L * np.cos(theta) / self.Kpp


HeliModel.__doc__ += field_table(HeliModel, indent="    ") + "\n"


def model_terms(model: HeliModel, theta: float, theta_dot: float, psi_dot: float
                ) -> tuple[tuple[float, float], tuple[float, float, float, float]]:
    """``F`` and ``M`` of eq. (7) as Python floats: ``((F0, F1), (M00, M01, M10, M11))``.

    The scalar hot path of the baselines: the same expressions, in the same order, as
    :meth:`HeliModel.F` and :meth:`HeliModel.M` (so the same floats), without building arrays.
    Given (N,) arrays of the three states instead of floats, every term is an (N,) array
    (the batched baselines); ``np.sin`` / ``np.cos`` then give the floats ``math`` gives, and
    squares are products (a float's ``x**2`` is libm's ``pow``, which an array's is not), so
    each row is the float the scalar call gives.
    """
    if isinstance(theta, np.ndarray):
        s, c = np.sin(theta), np.cos(theta)
    else:
        s, c = math.sin(theta), math.cos(theta)
    mL2 = model.m * model.L**2
    a2 = -model.m * model.g * model.L * c - model.Dp * theta_dot - mL2 * (psi_dot * psi_dot) * s * c
    b2 = -model.Dy * psi_dot + 2.0 * mL2 * psi_dot * theta_dot * s * c
    a1 = model.a1
    b1 = model.Jy + model.m * model.L**2 * (c * c)
    return (a2 / a1, b2 / b1), (model.Kpp / a1, model.Kpy / a1, model.Kyp / b1, model.Kyy / b1)


def solve2(m00: float, m01: float, m10: float, m11: float, b0: float, b1: float
           ) -> tuple[float, float]:
    """``[[m00, m01], [m10, m11]]^-1 [b0, b1]`` in closed form (Cramer's rule)."""
    det = m00 * m11 - m01 * m10
    return (m11 * b0 - m01 * b1) / det, (m00 * b1 - m10 * b0) / det
