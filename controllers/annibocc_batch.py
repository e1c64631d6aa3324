"""ANNIBOCC for N rigs at once: the law of :mod:`controllers.annibocc`, vectorised.

Zhao et al. (2023), eqs. (16), (26), (27), exactly as in :class:`controllers.annibocc.ANNIBOCC`
(same gains, same consistent-sign adaptive law, same forward-Euler discretisation), with the
state of every rig as one row: states (N, 4) -> u_d (N, 2), weights (N, n, 2). All rigs share
one nominal model (the controller's belief); their plants may differ. Agrees with the
single-rig class to round-off (a test holds them to 1e-12).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.annibocc import ANNIBOCCGains
from controllers.base import ControlOutput, Reference, check_dt, json_ready
from controllers.errors import ConstraintBreach, NonFiniteOutput
from controllers.model import HeliModel

__all__ = ["BatchANNIBOCC"]


class BatchANNIBOCC:
    """ANNIBOCC over ``n_rigs`` rigs.

    Parameters
    ----------
    model
        Nominal model shared by all rigs.
    dt
        Control period, s.
    n_rigs
        Number of rigs N.
    rng
        Optional generator for random RBF centres (shared by all rigs).
    initial_weights
        W(0), shape (n, 2) (same for every rig) or (N, n, 2); ``None`` = zeros.
    **gains
        Fields of :class:`~controllers.annibocc.ANNIBOCCGains`; unknown keywords raise
        ``TypeError``.
    """

    name = "annibocc"

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, *,
                 rng: np.random.Generator | None = None,
                 initial_weights: np.ndarray | None = None, **gains: Any) -> None:
        if int(n_rigs) < 1:
            raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
        self.model = model
        self.dt = check_dt(dt)
        self.n_rigs = int(n_rigs)
        self.gains = ANNIBOCCGains(**gains)
        self.network = self.gains.network(model, rng)
        n = self.network.n
        shape = (self.n_rigs, n, 2)
        w0 = np.zeros(shape) if initial_weights is None else np.array(initial_weights, float)
        self._w0 = np.broadcast_to(w0, shape).copy()
        self._sign = 1.0 if self.gains.adaptive_law == "consistent" else -1.0
        self.weights = self._w0.copy()
        self.u_prev = np.zeros((self.n_rigs, 2))

    def reset(self) -> None:
        """Every rig's W back to W(0) and its previous input to 0."""
        self.weights[...] = self._w0
        self.u_prev[...] = 0.0

    def _check(self, z1: np.ndarray, t: float) -> None:
        ka = self.gains.k_a
        bad = np.abs(z1) >= ka[None, :]
        if bad.any():
            rig, axis = np.argwhere(bad)[0]
            raise ConstraintBreach(int(axis), float(z1[rig, axis]), float(ka[axis]), t,
                                   rig=int(rig))

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs.

        Parameters
        ----------
        t
            Time, s.
        measured_state
            States, shape (N, 4): ``[theta, psi, theta_dot, psi_dot]`` per rig.
        reference
            A :class:`Reference` whose arrays have shape (2,) (shared) or (N, 2).

        Returns
        -------
        ControlOutput
            ``u_d`` of shape (N, 2); diagnostics ``z1, z2, alpha, v, nn_output`` (N, 2) and
            ``w_norm`` (N,).
        """
        x = np.asarray(measured_state, dtype=float)
        if x.shape != (self.n_rigs, 4):
            raise ValueError(f"measured_state must have shape ({self.n_rigs}, 4), got {x.shape}")
        if not np.isfinite(x).all():
            raise NonFiniteOutput(self.name, "measured_state", t)
        g = self.gains
        x1, x2 = x[:, :2], x[:, 2:]
        z1 = x1 - reference.y_d
        self._check(z1, t)
        alpha = reference.yd_dot - g.c1 * z1
        z2 = x2 - alpha
        alpha_dot = reference.yd_ddot - g.c1 * (x2 - reference.yd_dot)
        zeta = np.concatenate([x1, x2, np.broadcast_to(alpha_dot, x1.shape), self.u_prev],
                              axis=1)
        s = self.network.evaluate_batch(zeta)                       # (N, n)
        nn = np.einsum("kn,knj->kj", s, self.weights)               # (N, 2)

        m = self.model
        f = m.F(x1.T, x2.T).T                                       # (N, 2), broadcasts
        kmat = m.K
        m00 = kmat[0, 0] / m.a1
        m01 = kmat[0, 1] / m.a1
        b1 = m.b1(x1[:, 0])
        m10 = kmat[1, 0] / b1
        m11 = kmat[1, 1] / b1
        barrier = z1 / (g.k_a * g.k_a - z1 * z1)
        r = g.c2 * z2 + f + barrier + nn
        a = m00 * m00 + m01 * m01 + g.lam
        b = m00 * m10 + m01 * m11
        d = m10 * m10 + m11 * m11 + g.lam
        k = -(1.0 / m.kappa) / (a * d - b * b)
        v0 = k * (d * r[:, 0] - b * r[:, 1])
        v1 = k * (a * r[:, 1] - b * r[:, 0])
        u_d = np.stack([m00 * v0 + m10 * v1, m01 * v0 + m11 * v1], axis=1)
        if not np.all(np.isfinite(u_d)):
            raise NonFiniteOutput(self.name, "u_d", t)

        w_dot = s[:, :, None] * z2[:, None, :]
        w_dot *= self._sign
        w_dot -= g.sigma * self.weights
        w_dot *= g.gamma
        self.weights += self.dt * w_dot
        self.u_prev[...] = u_d
        return ControlOutput(u_d, {
            "z1": z1, "z2": z2, "alpha": alpha, "v": np.stack([v0, v1], axis=1),
            "nn_output": nn, "w_norm": np.sqrt(np.sum(self.weights**2, axis=(1, 2))),
        })

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({"name": self.name, "dt": self.dt, "n_rigs": self.n_rigs,
                           **self.gains.as_dict(), "rbf": self.network.describe()})
