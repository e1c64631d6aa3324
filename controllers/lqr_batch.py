"""The LQR+I baseline of :mod:`controllers.lqr` for N rigs at once.

Gains (the Riccati solution of the nominal model), feed-forward and integrators are those of
:class:`~controllers.lqr.LQRController`, which this class builds for its design; each rig is
one row of an (N, 4) state array and keeps its own integrators.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference
from controllers.batch_base import BatchOfLaw, checked_rows, reference_columns, state_columns
from controllers.lqr import LQRController
from controllers.model import HeliModel, model_terms, solve2

__all__ = ["BatchLQR"]


class BatchLQR(BatchOfLaw):
    """:class:`~controllers.lqr.LQRController` over ``n_rigs`` rigs.

    ``model``, ``dt`` (s), ``n_rigs`` and ``**gains`` as in
    :class:`~controllers.batch_base.BatchOfLaw`; the gains are the keywords of
    :class:`~controllers.lqr.LQRController`
    (``Q``, ``R``, ``theta0``, ``feedforward``).
    """

    name = "lqr"
    single = LQRController

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, **gains: Any) -> None:
        super().__init__(model, dt, n_rigs, **gains)
        self.K = self.law.K
        self.integral = np.zeros((self.n_rigs, 2))

    def reset(self) -> None:
        """Clear every rig's integrators."""
        self.integral[...] = 0.0

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs; diagnostics ``e, integral, tau, ff`` of shape (N, 2)."""
        th, ps, thd, psd = state_columns(measured_state, self.n_rigs, self.name, t)
        ydp, ydy, vdp, vdy, adp, ady = reference_columns(reference)
        e0, e1 = th - ydp, ps - ydy
        i0, i1 = self.integral[:, 0].copy(), self.integral[:, 1].copy()
        ed0, ed1 = thd - vdp, psd - vdy
        (a0, a1, a2, a3, a4, a5), (b0, b1, b2, b3, b4, b5) = self.K.tolist()
        f0, f1 = self._feedforward(ydp, vdp, vdy, adp, ady)
        tau0 = f0 - (a0 * e0 + a1 * e1 + a2 * ed0 + a3 * ed1 + a4 * i0 + a5 * i1)
        tau1 = f1 - (b0 * e0 + b1 * e1 + b2 * ed0 + b3 * ed1 + b4 * i0 + b5 * i1)
        kappa = self.model.kappa
        u = checked_rows(self.name, t, tau0 / kappa, tau1 / kappa)
        i0, i1 = i0 + self.dt * e0, i1 + self.dt * e1
        self.integral[:, 0], self.integral[:, 1] = i0, i1
        n = self.n_rigs
        ff = np.broadcast_to(np.stack(np.broadcast_arrays(f0, f1), -1), (n, 2))
        return ControlOutput(u, {"e": np.stack([e0, e1], 1), "integral": np.stack([i0, i1], 1),
                                 "tau": np.stack([tau0, tau1], 1), "ff": ff.copy()})

    def _feedforward(self, ydp: Any, vdp: Any, vdy: Any, adp: Any, ady: Any
                     ) -> tuple[Any, Any]:
        """The feed-forward tau of :mod:`controllers.lqr` (floats or (N,) columns), V."""
        m, mode = self.model, self.law.gains.feedforward
        if mode == "gravity":
            return m.gravity_voltage(ydp), 0.0
        if mode == "equilibrium":   # -M^-1 F at (theta_d, 0), at rest
            (f0, f1), mm = model_terms(m, ydp, 0.0, 0.0)
            t0, t1 = solve2(*mm, f0, f1)
            return -t0, -t1
        if mode == "model":          # inverse dynamics along the reference
            (f0, f1), mm = model_terms(m, ydp, vdp, vdy)
            return solve2(*mm, adp - f0, ady - f1)
        return 0.0, 0.0

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready): the single-rig law's, and ``n_rigs``."""
        return {**self.law.describe(), "n_rigs": self.n_rigs}
