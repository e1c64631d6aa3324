"""The compiled ends of a :class:`~twin.plant.batch.BatchTwin` period (numba, ``fast`` extra).

A period of every rig of an ideal batch with gear slack is, around its ``Batch.step``, a
dozen numpy calls on (N,) columns of the bound state rows: the servos' ``ctrl`` from
``u_d``, each motor's clamped follower (``drive + slack``), then the applied voltages
``tau``, the failure test (MuJoCo's warning counters unchanged, the velocities finite) and
the (N, 4) state. Each call walks the rows again, and after a step half of them come from
the cache of the batch's other thread. :func:`period_start` and :func:`period_end` do the
same in one pass over the rigs each, with the same IEEE operations in the same order (no
fast-math): the same floats as the numpy path, which stays the fallback where numba is
absent (``tests/test_batch_kernel.py`` holds them equal bit for bit).
"""

from __future__ import annotations

import math

from twin.plant.glue import rows_glue

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "follow", "period_start", "period_end"]

#: numba is installed: :class:`~twin.plant.batch.BatchTwin` runs the compiled ends.
AVAILABLE = numba is not None


#: The glue :func:`period_start` calls (numba's compilation of it, where installed).
_glue_rows = rows_glue


def period_start(u, servo, qpos, qvel, ctrl, lim, plan) -> None:  # noqa: ANN001 - arrays
    """The first substep's inputs of every rig: the servos' ``ctrl`` (columns ``servo``)
    from ``u`` (N, 2), V, then :func:`~twin.plant.glue.rows_glue` (the follower clamped
    into the motors; ``lim`` and ``plan`` as there)."""
    for i in range(u.shape[0]):
        ctrl[i, servo[0]] = u[i, 0]
        ctrl[i, servo[1]] = u[i, 1]
    _glue_rows(qpos, qvel, ctrl, lim, plan)


def period_end(qpos, qvel, ctrl, motor, xq, xd, warn, warn0, tau, x) -> bool:  # noqa: ANN001
    """After the period: ``tau`` (N, 2) from the motors' ``ctrl`` columns ``motor``, the
    state ``x`` (N, 4) from the ``qpos`` columns ``xq`` and ``qvel`` columns ``xd``;
    True if no rig needs :meth:`BatchTwin._failures <twin.plant.batch.BatchTwin._failures>`'
    per-rig test: every warning counter ``warn[..., 1]`` equals its ``warn0`` and every
    position and velocity is finite."""
    ok = True
    for i in range(tau.shape[0]):
        tau[i, 0] = ctrl[i, motor[0]]
        tau[i, 1] = ctrl[i, motor[1]]
        x[i, 0] = qpos[i, xq[0]]
        x[i, 1] = qpos[i, xq[1]]
        x[i, 2] = qvel[i, xd[0]]
        x[i, 3] = qvel[i, xd[1]]
        for j in range(qvel.shape[1]):
            if not math.isfinite(qvel[i, j]):
                ok = False
        for j in range(qpos.shape[1]):
            if not math.isfinite(qpos[i, j]):
                ok = False
        for j in range(warn0.shape[1]):
            if warn[i, j, 1] != warn0[i, j]:
                ok = False
    return ok


#: The files the compiled ends are built from (numba links the glue into period_start's
#: cache entry; each function is keyed on their digest, :mod:`controllers._jit_cache`, so an
#: edit of glue.py alone recompiles period_start too).
SOURCES = (__name__, "twin.plant.glue")

if AVAILABLE:   # compiled from the functions above (period_start finds _glue_rows by name)
    from controllers._jit_cache import keyed, source_digest

    _DIGEST = source_digest(*SOURCES)

    def _jit(func):  # noqa: ANN001, ANN202 - a function, its dispatcher
        """``numba.njit(cache=True, nogil=True)`` keyed on :data:`SOURCES`' digest."""
        return numba.njit(cache=True, nogil=True)(keyed(func, _DIGEST))

    _glue_rows = _jit(rows_glue)
    period_start, period_end = _jit(period_start), _jit(period_end)

#: The later substeps' inputs: the glue alone (the servos keep the period's ``ctrl``, or
#: MuJoCo's reset of a rig that failed in the period's first substep).
follow = _glue_rows

