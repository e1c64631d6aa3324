r"""LQR with integral action (LQR+I), the Quanser 2-DOF Helicopter lab baseline.

Not in Zhao et al. (2023); it linearises their model (6)-(11) (eqs. 4-5) at an operating
point and adds Quanser's gravity feed-forward ``Vff = (m g L / Kpp) cos(theta_d)``.

Design (on the applied input tau)
---------------------------------
Augmented state ``xi = [theta, psi, theta_dot, psi_dot, int(theta - theta_d), int(psi - psi_d)]``.
At the operating point ``theta0`` (``psi`` is cyclic, rates 0) the equilibrium input is
``tau0 = -M(theta0)^-1 F(theta0, 0)``; then

    A = [[0, I, 0], [J_x1, J_x2, 0], [I, 0, 0]],   B = [[0], [M(theta0)], [0]]

with ``J_x1, J_x2`` the Jacobians of ``F(x1, x2) + M(x1) tau0`` at the point (central
differences of the nominal model, step 1e-6; the Coriolis terms vanish at zero rate).
``K = R^-1 B^T P`` with ``P`` from :func:`scipy.linalg.solve_continuous_are`, which minimises
``J = int_0^inf (xi^T Q xi + tau~^T R tau~) dt = xi0^T P xi0`` (equivalently
``1/2 int (...) = 1/2 xi0^T P xi0``). Defaults are Quanser's ``Q = diag(200, 150, 100, 200, 50,
50)``, ``R = I``.

Control: ``tau = ff(theta_d) - K [x - x_d; int e]`` and ``u_d = tau / kappa`` (the design is on
``tau``; dividing by the nominal backlash slope is the usual lab choice; the backlash offsets
are not compensated, the integrator absorbs their mean). ``feedforward="gravity"`` (Quanser's
lab controller exactly): ``ff = [gravity_voltage(theta_d), 0]``; ``"equilibrium"``:
``ff = -M^-1 F(theta_d, 0)`` (also cancels the gravity voltage's cross-coupling into yaw);
``"model"``: the inverse dynamics along the reference,
``ff = M(y_d)^-1 (yd_ddot - F(y_d, yd_dot))`` (the textbook
tracking feed-forward, the default; it equals ``"equilibrium"`` for a set-point and contains
Quanser's gravity term); ``"none"``: ``ff = 0``. With the Quanser weights, ``"gravity"`` lags
the paper's 1 rad/s sinusoid by up to 10 deg in yaw on ``quanser-heli``; ``"model"`` keeps it
near 1 deg (``python tools/reproduce_paper.py``).
The integrators are forward Euler at ``dt`` and live in the controller (``reset()`` clears
them). The reference's derivatives set ``x_d = [y_d, yd_dot]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.linalg

from controllers.base import DiagnosticsLayout, check_dt, json_ready
from controllers.gains import Gains, gain
from controllers.model import HeliModel, model_terms, solve2
from controllers.stepping import FLOATS, Ops, SteppedLaw

__all__ = ["LQRController", "LQRGains", "lqr_gains", "linearise", "feedforward",
           "PAPER_TUNED_GAINS", "QUANSER_Q", "QUANSER_R"]

QUANSER_Q = (200.0, 150.0, 100.0, 200.0, 50.0, 50.0)
"""Diagonal of Quanser's LQR+I state weight for [theta psi theta_dot psi_dot int_theta int_psi]."""
QUANSER_R = (1.0, 1.0)
"""Diagonal of Quanser's input weight R = I."""

#: Gain set ``paper-tuned``: Q and R found by ``heli2dof tune --controller lqr --params paper
#: --perturb 0.2 --n 16 --duration 25 --trials 30`` (seed 0; trial 29 of 30, p95 peak error
#: 0.83 deg over the 16 drawn rigs, no breach), rounded to 3 digits. Quanser's Q and R
#: (:data:`QUANSER_Q`, :data:`QUANSER_R`) stay the default.
PAPER_TUNED_GAINS: dict[str, tuple[float, ...]] = {
    "Q": (7590.0, 2.0, 1990.0, 609.0, 379.0, 3460.0), "R": (0.0259, 0.0153)}

#: Diagnostics of :meth:`LQRController.compute`, in packing order.
DIAGNOSTICS = DiagnosticsLayout([("e", 2), ("integral", 2), ("tau", 2), ("ff", 2)])

Feedforward = Literal["gravity", "equilibrium", "model", "none"]


def equilibrium_input(model: HeliModel, theta: float) -> np.ndarray:
    """``tau0 = -M^-1 F`` that holds pitch ``theta`` at rest, V."""
    x1 = np.array([theta, 0.0])
    return -np.linalg.solve(model.M(x1), model.F(x1, np.zeros(2)))


def linearise(model: HeliModel, theta0: float = 0.0,
              step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Augmented ``(A, B)`` of the module docstring at pitch ``theta0`` (rad).

    Returns
    -------
    A : numpy.ndarray
        (6, 6), 1/s.
    B : numpy.ndarray
        (6, 2), rad/s^2/V in rows 2-3.
    """
    tau0 = equilibrium_input(model, theta0)
    x0 = np.array([theta0, 0.0, 0.0, 0.0])
    jac = np.empty((2, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = step
        hi, lo = x0 + dx, x0 - dx
        jac[:, j] = (model.accel(hi[:2], hi[2:], tau0) - model.accel(lo[:2], lo[2:], tau0)) \
            / (2.0 * step)
    a = np.zeros((6, 6))
    a[0:2, 2:4] = np.eye(2)
    a[2:4, 0:4] = jac
    a[4:6, 0:2] = np.eye(2)
    b = np.zeros((6, 2))
    b[2:4, :] = model.M(x0[:2])
    return a, b


def lqr_gains(model: HeliModel, Q: Any = QUANSER_Q, R: Any = QUANSER_R,
              theta0: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LQR+I gains from the continuous algebraic Riccati equation.

    Parameters
    ----------
    model
        Nominal model.
    Q
        State weight, (6,) diagonal or (6, 6).
    R
        Input weight, (2,) diagonal or (2, 2), 1/V^2.
    theta0
        Pitch of the operating point, rad.

    Returns
    -------
    K, P, A, B
        Gain (2, 6) in V per state unit, ARE solution (6, 6), and the linear model.
    """
    q = _weight(Q, 6, "Q")
    r = _weight(R, 2, "R")
    a, b = linearise(model, theta0)
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    k = np.linalg.solve(r, b.T @ p)
    return k, p, a, b


def _weight(w: Any, n: int, name: str) -> np.ndarray:
    arr = np.asarray(w, dtype=float)
    if arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n},) or ({n}, {n}), got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class LQRGains(Gains):
    """Design settings of LQR+I (defaults: Quanser's weights, model feed-forward).

    Attributes
    ----------
    Q
        State weight for ``[theta, psi, theta_dot, psi_dot, int_theta, int_psi]``: a
        diagonal (6,) or a full (6, 6).
    R
        Input weight, (2,) diagonal or (2, 2), 1/V^2.
    theta0
        Linearisation pitch, rad.
    feedforward
        ``"model"`` (default), ``"gravity"`` (Quanser's), ``"equilibrium"`` or ``"none"``.
    """

    Q: Any = gain(QUANSER_Q, "weight", n=6, doc="state weight (diagonal or 6x6)")
    R: Any = gain(QUANSER_R, "weight", n=2, unit="1/V^2", doc="input weight (diagonal or 2x2)")
    theta0: float = gain(0.0, "float", unit="rad", doc="linearisation pitch")
    feedforward: Feedforward = gain("model", "choice",
                                    choices=("gravity", "equilibrium", "model", "none"),
                                    doc="feed-forward of the module docstring")


def feedforward(model: HeliModel, mode: str, ydp: Any, vdp: Any, vdy: Any, adp: Any,
                ady: Any, ops: Ops = FLOATS) -> tuple[Any, Any]:
    """The feed-forward tau of the module docstring, V (closed-form 2x2 algebra), from the
    reference on floats or (N,) columns (``ops`` as in :mod:`controllers.stepping`)."""
    if mode == "gravity":
        return model.gravity_voltage(ydp, cos=ops.cos), 0.0
    if mode == "equilibrium":   # -M^-1 F at (theta_d, 0), at rest
        (f0, f1), mm = model_terms(model, ydp, 0.0, 0.0)
        t0, t1 = solve2(*mm, f0, f1)
        return -t0, -t1
    if mode == "model":  # inverse dynamics along the reference
        (f0, f1), mm = model_terms(model, ydp, vdp, vdy)
        return solve2(*mm, adp - f0, ady - f1)
    return 0.0, 0.0


class LQRController(SteppedLaw):
    """LQR+I tracking controller (see module docstring).

    Parameters
    ----------
    model
        Nominal model.
    dt
        Control period, s.
    **gains
        Fields of :class:`LQRGains` (``Q``, ``R``, ``theta0``, ``feedforward``); an unknown
        keyword raises ``TypeError``.
    """

    name = "lqr"
    DIAGNOSTICS = DIAGNOSTICS
    state_fields = ("int_pitch", "int_yaw")

    def __init__(self, model: HeliModel, dt: float, **gains: Any) -> None:
        self.model = model
        self.dt = check_dt(dt)
        g = self.gains = LQRGains(**gains)
        self.K, self.P, self.A, self.B = lqr_gains(model, g.Q, g.R, g.theta0)
        self._k = tuple(self.K.tolist())
        self.reset()

    #: The integrators [int theta, int psi], rad s (a copy of the memory)
    integral = SteppedLaw.memory

    def step(self, ops: Ops, th: Any, ps: Any, thd: Any, psd: Any, ydp: Any, ydy: Any,
             vdp: Any, vdy: Any, adp: Any, ady: Any, state: tuple[Any, ...]
             ) -> tuple[Any, Any, tuple[Any, ...], tuple[Any, ...]]:
        """``tau = ff - K xi``, ``xi = [e, e_dot, integral]``, ``u_d = tau / kappa`` on floats
        or (N,) columns (:mod:`controllers.stepping`); ``K xi`` summed term by term.
        Diagnostics ``e`` (rad), ``integral`` (rad s, after the step), ``tau`` and ``ff``
        (V); ``state`` is the integrators (forward Euler)."""
        i0, i1 = state
        e0, e1 = th - ydp, ps - ydy
        ed0, ed1 = thd - vdp, psd - vdy
        (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5) = self._k
        f0, f1 = feedforward(self.model, self.gains.feedforward, ydp, vdp, vdy, adp, ady,
                             ops)
        tau0 = f0 - (a0 * e0 + a1 * e1 + a2 * ed0 + a3 * ed1 + a4 * i0 + a5 * i1)
        tau1 = f1 - (b0 * e0 + b1 * e1 + b2 * ed0 + b3 * ed1 + b4 * i0 + b5 * i1)
        kappa = self.model.kappa
        i0, i1 = i0 + self.dt * e0, i1 + self.dt * e1
        return (tau0 / kappa, tau1 / kappa, (e0, e1, i0, i1, tau0, tau1, f0, f1),
                (i0, i1))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({"name": self.name, "dt": self.dt, **self.gains.as_dict(),
                           "K": self.K, "design": "on tau; u_d = tau / kappa"})
