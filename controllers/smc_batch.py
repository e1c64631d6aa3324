"""The sliding-mode baseline of :mod:`controllers.smc` for N rigs at once.

The law, gains and design notes are those of :class:`~controllers.smc.SlidingModeController`
(which this class builds to validate and describe its gains); each rig is one row of an
(N, 4) state array, and each rig's ``u_d`` is the float the single-rig law gives.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference
from controllers.batch_base import BatchOfLaw, checked_rows, reference_columns, state_columns
from controllers.model import HeliModel
from controllers.smc import SlidingModeController, sliding_mode

__all__ = ["BatchSMC"]


def _saturate(x: np.ndarray) -> np.ndarray:
    """``x`` clipped to [-1, 1] per entry."""
    return np.clip(x, -1.0, 1.0)


class BatchSMC(BatchOfLaw):
    """:class:`~controllers.smc.SlidingModeController` over ``n_rigs`` rigs.

    ``model``, ``dt`` (s), ``n_rigs`` and ``**gains`` as in
    :class:`~controllers.batch_base.BatchOfLaw`; the gains are the keywords of
    :class:`~controllers.smc.SlidingModeController`.
    """

    name = "smc"
    single = SlidingModeController

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, **gains: Any) -> None:
        super().__init__(model, dt, n_rigs, **gains)
        self._tau_prev = np.zeros((self.n_rigs, 2))
        self._offset = np.zeros((self.n_rigs, 2))

    def reset(self) -> None:
        """Forget every rig's previous command."""
        self._tau_prev[...] = 0.0
        self._offset[...] = 0.0

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs; diagnostics ``e, e_dot, s, tau_cmd`` of shape (N, 2)."""
        law = self.law
        th, ps, thd, psd = state_columns(measured_state, self.n_rigs, self.name, t)
        e0, e1, ed0, ed1, s0, s1, tc0, tc1 = sliding_mode(
            law.gains, self.model, th, ps, thd, psd, *reference_columns(reference),
            saturate=_saturate, signum=np.sign)
        m = self.model
        u0, u1 = tc0 / m.kappa, tc1 / m.kappa
        if law.gains.backlash_inverse:
            p, o = self._tau_prev, self._offset
            o0 = np.where(tc0 > p[:, 0], m.B1, np.where(tc0 < p[:, 0], m.B2, o[:, 0]))
            o1 = np.where(tc1 > p[:, 1], m.B1, np.where(tc1 < p[:, 1], m.B2, o[:, 1]))
            o[:, 0], o[:, 1] = o0, o1
            u0, u1 = u0 + o0, u1 + o1
        u = checked_rows(self.name, t, u0, u1)
        self._tau_prev[:, 0], self._tau_prev[:, 1] = tc0, tc1
        return ControlOutput(u, {"e": np.stack([e0, e1], 1), "e_dot": np.stack([ed0, ed1], 1),
                                 "s": np.stack([s0, s1], 1),
                                 "tau_cmd": np.stack([tc0, tc1], 1)})

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready): the single-rig law's, and ``n_rigs``."""
        return {**self.law.describe(), "n_rigs": self.n_rigs}
