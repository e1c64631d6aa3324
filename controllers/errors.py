"""Typed errors of the control laws.

A controller never returns NaN or Inf and never silently clips a barrier violation: it
raises one of these, and the safety layer above it (HAL / closed loop) turns the error
into a safe stop. The barrier Lyapunov function of Zhao et al. (2023), eqs. (20)-(22),
is singular at ``|z1_i| = k_a_i``; :class:`ConstraintBreach` is that event.
"""

from __future__ import annotations

__all__ = ["ControllerError", "ConstraintBreach", "NonFiniteOutput"]


class ControllerError(RuntimeError):
    """Base class of every error a control law raises while running."""


class ConstraintBreach(ControllerError):
    """The output-error constraint ``|z1_i| < k_a_i`` of eq. (20) is violated.

    Parameters
    ----------
    axis
        Index of the violating axis (0 = pitch, 1 = yaw).
    z1
        Tracking error ``x1_i - y_d_i`` at the breach, rad.
    k_a
        The bound of that axis, rad.
    t
        Controller time of the breach, s (``nan`` if unknown).
    rig
        Index of the rig in a batch, ``None`` for a single rig.
    """

    def __init__(self, axis: int, z1: float, k_a: float, t: float = float("nan"),
                 rig: int | None = None) -> None:
        self.axis = int(axis)
        self.z1 = float(z1)
        self.k_a = float(k_a)
        self.t = float(t)
        self.rig = rig
        name = ("pitch", "yaw")[self.axis] if self.axis in (0, 1) else str(self.axis)
        where = "" if rig is None else f" of rig {rig}"
        super().__init__(
            f"output constraint breached on {name} axis{where} at t={self.t:.6g} s: "
            f"|z1|={abs(self.z1):.6g} rad >= k_a={self.k_a:.6g} rad")


class NonFiniteOutput(ControllerError):
    """A control law produced NaN or Inf (bad input state, or numerical blow-up).

    Parameters
    ----------
    controller
        Name of the controller.
    what
        Which quantity was not finite (e.g. ``"u_d"``).
    t
        Controller time, s.
    """

    def __init__(self, controller: str, what: str, t: float = float("nan")) -> None:
        self.controller = controller
        self.what = what
        self.t = float(t)
        super().__init__(f"{controller}: non-finite {what} at t={self.t:.6g} s")
