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
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from controllers.parameters import ParameterError, Rule, check_fields, field_table, param

__all__ = ["HeliModel", "ModelConstants", "eq7", "model_terms", "solve2"]


class ModelConstants(NamedTuple):
    """The combinations of :class:`HeliModel` fields that eq. (7) uses (SI units).

    ``a1 = Jp + m L^2`` (kg m^2), ``mL2 = m L^2`` (kg m^2), ``mgL = m g L`` (N m), and the
    fields ``Dp, Dy`` (N m s/rad), ``Jy`` (kg m^2), ``Kpp, Kpy, Kyp, Kyy`` (N m/V).
    """

    a1: float
    mL2: float
    mgL: float
    Dp: float
    Dy: float
    Jy: float
    Kpp: float
    Kpy: float
    Kyp: float
    Kyy: float


def eq7(k: Any, sin_theta: Any, cos_theta: Any, theta_dot: Any, psi_dot: Any
        ) -> tuple[Any, Any, Any, Any, Any, Any]:
    """``F`` and ``M`` of eq. (7): ``(F0, F1, M00, M01, M10, M11)``, rad/s^2 and rad/s^2/V.

    With ``a2 = -m g L cos(theta) - Dp theta_dot - m L^2 psi_dot^2 sin(theta) cos(theta)``,
    ``b1 = Jy + m L^2 cos^2(theta)``, ``b2 = -Dy psi_dot + 2 m L^2 psi_dot theta_dot
    sin(theta) cos(theta)``: ``F = [a2 / a1, b2 / b1]`` and
    ``M = [[Kpp / a1, Kpy / a1], [Kyp / b1, Kyy / b1]]``.

    The one place these expressions are written. Plain arithmetic (squares as products: a
    Python float's ``x**2`` is libm's ``pow``, an array's is not), so one source serves
    Python floats (the scalar baselines), numpy arrays of any shape (the batched laws: one
    entry per rig) and numba (the compiled ANNIBOCC step jits this very function).

    Parameters
    ----------
    k
        Anything with the attributes of :class:`ModelConstants` (that tuple, or a numpy
        record of the compiled step).
    sin_theta, cos_theta
        ``sin`` and ``cos`` of the pitch angle (the caller picks ``math`` or ``numpy``).
    theta_dot, psi_dot
        Pitch and yaw rates, rad/s.
    """
    s, c = sin_theta, cos_theta
    f0 = (-k.mgL * c - k.Dp * theta_dot - k.mL2 * (psi_dot * psi_dot) * s * c) / k.a1
    b1 = k.Jy + k.mL2 * (c * c)
    f1 = (-k.Dy * psi_dot + 2.0 * k.mL2 * psi_dot * theta_dot * s * c) / b1
    return f0, f1, k.Kpp / k.a1, k.Kpy / k.a1, k.Kyp / b1, k.Kyy / b1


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

    @cached_property
    def constants(self) -> ModelConstants:
        """The constants of eq. (7) as Python floats (computed once per model)."""
        return ModelConstants(a1=self.a1, mL2=self.m * self.L**2,
                              mgL=self.m * self.g * self.L, Dp=self.Dp, Dy=self.Dy,
                              Jy=self.Jy, Kpp=self.Kpp, Kpy=self.Kpy, Kyp=self.Kyp,
                              Kyy=self.Kyy)

    def F(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        """Drift term F(x1, x2) = [a2/a1, b2/b1] of eq. (7), rad/s^2 (see :func:`eq7`)."""
        theta = x1[0]
        f0, f1, *_ = eq7(self.constants, np.sin(theta), np.cos(theta), x2[0], x2[1])
        return np.array([f0, f1])

    def M(self, x1: np.ndarray) -> np.ndarray:
        """Input matrix M(x1) of eq. (7), rad/s^2 per V (see :func:`eq7`)."""
        theta = x1[0]
        _, _, m00, m01, m10, m11 = eq7(self.constants, np.sin(theta), np.cos(theta), 0.0, 0.0)
        return np.array([[m00, m01], [m10, m11]])

    def accel(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Right-hand side of eq. (6): x2_dot = F + M tau, rad/s^2."""
        return self.F(x1, x2) + self.M(x1) @ np.asarray(tau, dtype=float)

    def gravity_voltage(self, theta: Any, cos: Any = np.cos) -> Any:
        """Pitch voltage that holds ``theta`` against gravity, ``m g L cos(theta) / Kpp``, V.

        ``cos`` is ``np.cos`` (default) or ``math.cos`` (a Python float, the same value).
        """
        return self.m * self.g * self.L * cos(theta) / self.Kpp


HeliModel.__doc__ += field_table(HeliModel, indent="    ") + "\n"


def model_terms(model: HeliModel, theta: float, theta_dot: float, psi_dot: float
                ) -> tuple[tuple[float, float], tuple[float, float, float, float]]:
    """``F`` and ``M`` of eq. (7) as Python floats: ``((F0, F1), (M00, M01, M10, M11))``.

    The scalar hot path of the baselines: :func:`eq7` on ``math.sin`` / ``math.cos``, so the
    same floats as :meth:`HeliModel.F` and :meth:`HeliModel.M`, without building arrays.
    Given (N,) arrays of the three states instead of floats, every term is an (N,) array
    (the batched baselines; ``M00, M01`` stay floats, they do not depend on the state);
    ``np.sin`` / ``np.cos`` then give the floats ``math`` gives, so each row is the float the
    scalar call gives.
    """
    sin, cos = (np.sin, np.cos) if isinstance(theta, np.ndarray) else (math.sin, math.cos)
    f0, f1, m00, m01, m10, m11 = eq7(model.constants, sin(theta), cos(theta), theta_dot,
                                     psi_dot)
    return (f0, f1), (m00, m01, m10, m11)


def solve2(m00: float, m01: float, m10: float, m11: float, b0: float, b1: float
           ) -> tuple[float, float]:
    """``[[m00, m01], [m10, m11]]^-1 [b0, b1]`` in closed form (Cramer's rule)."""
    det = m00 * m11 - m01 * m10
    return (m11 * b0 - m01 * b1) / det, (m00 * b1 - m10 * b0) / det
