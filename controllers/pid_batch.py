"""The PID baseline of :mod:`controllers.pid` for N rigs at once.

Gains, decoupling, gravity feed-forward and anti-windup are those of
:class:`~controllers.pid.PIDController`, which this class builds for its design; each rig is
one row of an (N, 4) state array and keeps its own integrators.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference
from controllers.batch_base import BatchOfLaw, checked_rows, reference_columns, state_columns
from controllers.model import HeliModel
from controllers.pid import PIDController, pid_request

__all__ = ["BatchPID"]


class BatchPID(BatchOfLaw):
    """:class:`~controllers.pid.PIDController` over ``n_rigs`` rigs.

    ``model``, ``dt`` (s), ``n_rigs`` and ``**gains`` as in
    :class:`~controllers.batch_base.BatchOfLaw`; the gains are the keywords of
    :class:`~controllers.pid.PIDController`.
    """

    name = "pid"
    single = PIDController

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, **gains: Any) -> None:
        super().__init__(model, dt, n_rigs, **gains)
        self.integral = np.zeros((self.n_rigs, 2))

    def reset(self) -> None:
        """Clear every rig's integral contributions."""
        self.integral[...] = 0.0

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs; diagnostics ``e, p, i, d, saturated`` of shape (N, 2)."""
        law = self.law
        th, ps, thd, psd = state_columns(measured_state, self.n_rigs, self.name, t)
        ydp, ydy = reference_columns(reference)[:2]
        ki0, ki1 = law.ki.tolist()
        i0, i1 = self.integral[:, 0].copy(), self.integral[:, 1].copy()
        (d00, d01), (d10, d11) = law.decoupling.tolist()
        e0, e1, p0, p1, dd0, dd1, r0, r1 = pid_request(law, th, ps, thd, psd, ydp, ydy, i0, i1)
        vp, vy = law.voltage_limits.tolist()
        u0, u1 = np.clip(r0, -vp, vp), np.clip(r1, -vy, vy)
        u = checked_rows(self.name, t, u0, u1)
        x0, x1 = r0 - u0, r1 - u1
        st0, st1 = ki0 * e0 * self.dt, ki1 * e1 * self.dt
        if law.anti_windup:
            g0, g1 = np.sign(x0), np.sign(x1)
            st0 = np.where((g0 * d00 * st0 > 0) | (g1 * d10 * st0 > 0), 0.0, st0)
            st1 = np.where((g0 * d01 * st1 > 0) | (g1 * d11 * st1 > 0), 0.0, st1)
            lim = law.integral_limit
            i0, i1 = np.clip(i0 + st0, -lim, lim), np.clip(i1 + st1, -lim, lim)
        else:
            i0, i1 = i0 + st0, i1 + st1
        self.integral[:, 0], self.integral[:, 1] = i0, i1
        return ControlOutput(u, {
            "e": np.stack([e0, e1], 1), "p": np.stack([p0, p1], 1),
            "i": np.stack([i0, i1], 1), "d": np.stack([dd0, dd1], 1),
            "saturated": np.stack([x0 != 0, x1 != 0], 1).astype(float)})

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready): the single-rig law's, and ``n_rigs``."""
        return {**self.law.describe(), "n_rigs": self.n_rigs}
