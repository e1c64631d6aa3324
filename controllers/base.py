"""Controller protocol, reference sample and control output shared by every law.

State convention (Zhao et al. 2023, eq. 6): ``measured_state = [theta, psi, theta_dot,
psi_dot]`` in rad and rad/s; the controller returns the *desired* input ``u_d`` in V, which
the plant passes through the backlash of eq. (1) to get the applied ``tau``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from controllers.errors import NonFiniteOutput

__all__ = ["Reference", "ControlOutput", "Controller", "as_state", "checked_output",
           "as_pair", "json_ready"]


@dataclass(frozen=True)
class Reference:
    """Desired output and its first two time derivatives at one instant.

    Attributes
    ----------
    y_d
        Desired ``[theta, psi]``, rad, shape (2,).
    yd_dot
        Its time derivative, rad/s, shape (2,).
    yd_ddot
        Its second time derivative, rad/s^2, shape (2,).
    """

    y_d: np.ndarray
    yd_dot: np.ndarray
    yd_ddot: np.ndarray

    @classmethod
    def constant(cls, y_d: Any) -> Reference:
        """A set-point: ``y_d`` with zero derivatives."""
        y = as_pair(y_d, "y_d")
        return cls(y, np.zeros(2), np.zeros(2))


@dataclass(frozen=True)
class ControlOutput:
    """Result of one controller step.

    Attributes
    ----------
    u_d
        Desired input ``[Vp, Vy]`` before backlash, V, shape (2,). Always finite.
    diagnostics
        Named internal signals for logging (floats or small arrays, SI units).
    """

    u_d: np.ndarray
    diagnostics: dict[str, float | np.ndarray] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """What the closed loop, the HAL and replay need from a control law.

    Attributes
    ----------
    name
        Registry name (one of ``controllers.CONTROLLER_NAMES`` for the built-in laws).
    dt
        Control period, s, fixed at construction.
    """

    name: str
    dt: float

    def reset(self) -> None:
        """Return every internal state (weights, integrators, memories) to its initial value."""
        ...

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One control step at time ``t`` (s) from ``[theta, psi, theta_dot, psi_dot]``."""
        ...

    def describe(self) -> dict[str, Any]:
        """Gains and settings, JSON-serialisable, for recording metadata."""
        ...


def as_pair(value: Any, name: str) -> np.ndarray:
    """A float array of shape (2,) from a scalar or a length-2 sequence.

    Raises
    ------
    ValueError
        If ``value`` has another shape.
    """
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(2, float(arr))
    if arr.ndim == 2 and arr.shape == (2, 2):
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            raise ValueError(f"{name} must be diagonal, got {arr.tolist()}")
        arr = np.diag(arr).copy()
    if arr.shape != (2,):
        raise ValueError(f"{name} must be a scalar, a pair or a diagonal 2x2, got shape "
                         f"{arr.shape}")
    return arr


def as_state(measured_state: Any, name: str = "controller",
             t: float = float("nan")) -> np.ndarray:
    """Validate and return the measured state as a float array of shape (4,).

    Raises
    ------
    ValueError
        Wrong shape.
    NonFiniteOutput
        A NaN/Inf entry (the output would be non-finite; ``what="measured_state"``).
    """
    x = np.asarray(measured_state, dtype=float)
    if x.shape != (4,):
        raise ValueError(f"measured_state must have shape (4,), got {x.shape}")
    if not np.isfinite(x).all():
        raise NonFiniteOutput(name, "measured_state", t)
    return x


def checked_output(name: str, t: float, u_d: np.ndarray) -> np.ndarray:
    """Return ``u_d`` if it is finite, else raise :class:`NonFiniteOutput`."""
    if not (math.isfinite(u_d[0]) and math.isfinite(u_d[1])):
        raise NonFiniteOutput(name, "u_d", t)
    return u_d


def check_dt(dt: float) -> float:
    """Validate a control period, s."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a positive finite period in s, got {dt!r}")
    return dt


def json_ready(value: Any) -> Any:
    """Convert numpy arrays and scalars (also nested in dicts/lists) to plain Python."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value
