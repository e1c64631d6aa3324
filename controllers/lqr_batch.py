"""The LQR+I baseline of :mod:`controllers.lqr` for N rigs at once.

Gains (the Riccati solution of the nominal model), feed-forward and integrators are those of
:class:`~controllers.lqr.LQRController`, whose own ``step`` runs on (N,) columns
(:class:`~controllers.batch_base.BatchOfLaw`); each rig keeps its own integrators.
"""

from __future__ import annotations

from controllers.batch_base import BatchOfLaw
from controllers.lqr import LQRController

__all__ = ["BatchLQR"]


class BatchLQR(BatchOfLaw):
    """:class:`~controllers.lqr.LQRController` over ``n_rigs`` rigs: ``BatchLQR(model, dt,
    n_rigs, **gains)`` with the gains of the single-rig law (``Q``, ``R``, ``theta0``,
    ``feedforward``); diagnostics ``e, integral, tau, ff`` of shape (N, 2)."""

    name = "lqr"
    single = LQRController

