"""The PID baseline of :mod:`controllers.pid` for N rigs at once.

Gains, decoupling, gravity feed-forward and anti-windup are those of
:class:`~controllers.pid.PIDController`, whose own ``step`` runs on (N,) columns
(:class:`~controllers.batch_base.BatchOfLaw`); each rig keeps its own integrators.
"""

from __future__ import annotations

from controllers.batch_base import BatchOfLaw
from controllers.pid import PIDController

__all__ = ["BatchPID"]


class BatchPID(BatchOfLaw):
    """:class:`~controllers.pid.PIDController` over ``n_rigs`` rigs: ``BatchPID(model, dt,
    n_rigs, **gains)`` with the gains of the single-rig law; diagnostics ``e, p, i, d,
    saturated`` of shape (N, 2)."""

    name = "pid"
    single = PIDController
