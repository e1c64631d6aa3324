"""The sliding-mode baseline of :mod:`controllers.smc` for N rigs at once.

The law, gains and design notes are those of :class:`~controllers.smc.SlidingModeController`,
whose own ``step`` runs on (N,) columns (:class:`~controllers.batch_base.BatchOfLaw`); each
rig's ``u_d`` is the float the single-rig law gives.
"""

from __future__ import annotations

from controllers.batch_base import BatchOfLaw
from controllers.smc import SlidingModeController

__all__ = ["BatchSMC"]


class BatchSMC(BatchOfLaw):
    """:class:`~controllers.smc.SlidingModeController` over ``n_rigs`` rigs: ``BatchSMC(model,
    dt, n_rigs, **gains)`` with the gains of the single-rig law; diagnostics ``e, e_dot, s,
    tau_cmd`` of shape (N, 2)."""

    name = "smc"
    single = SlidingModeController
