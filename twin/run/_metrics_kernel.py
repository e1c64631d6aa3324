"""The compiled step of :meth:`RunMetrics.add <twin.run.metrics.RunMetrics.add>` (numba, the
``fast`` extra): one control step of every rig in one pass.

The numpy form of a sweep's step is about twenty calls on (N, 2) arrays, each walking its
arrays again (between two steps the law's weights and MuJoCo's data have moved them out of
the cache). :func:`add_step` does the same operations per rig and axis in one loop, in the
numpy form's order and with its floats (``np.maximum``'s NaN kept, no fast-math), so the
figures are the same bit for bit (``tests/test_run_metrics_step.py``); where numba is
absent the numpy form runs.
"""

from __future__ import annotations

import math

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "add_step"]

#: numba is installed: :class:`~twin.run.metrics.RunMetrics` adds a whole step compiled.
AVAILABLE = numba is not None


def _max(a: float, b: float) -> float:
    """``np.maximum`` of two floats: NaN if either is NaN."""
    return a if (a >= b or a != a) else b


def add_step(err, u_d, tau, sent, k_a, steps, breaches, sumsq, max_err, max_u, saturated,
             tv, prev_tau, has_tau, max_tau) -> bool:  # noqa: ANN001 - arrays
    """One step (R, 2) of every rig into the accumulators (the arrays of
    :class:`~twin.run.metrics.RunMetrics`, in place); False, with nothing changed, unless
    every rig's ``tau`` is finite and follows an earlier one (then the numpy form, which
    handles the rest, runs instead)."""
    n = err.shape[0]
    for i in range(n):
        if not (has_tau[i] and math.isfinite(tau[i, 0]) and math.isfinite(tau[i, 1])):
            return False
    for i in range(n):
        steps[i] += 1
        a0 = abs(err[i, 0])
        a1 = abs(err[i, 1])
        if a0 >= k_a[0] or a1 >= k_a[1]:
            breaches[i] += 1
        for c in range(2):
            e = err[i, c]
            sumsq[i, c] += e * e
            max_err[i, c] = _max(max_err[i, c], a0 if c == 0 else a1)
            u = u_d[i, c]
            max_u[i, c] = _max(max_u[i, c], abs(u))
            if sent[i, c] != u:
                saturated[i, c] += 1
            t = tau[i, c]
            tv[i, c] += abs(t - prev_tau[i, c])
            prev_tau[i, c] = t
            max_tau[i, c] = _max(max_tau[i, c], abs(t))
    return True


if AVAILABLE:   # compiled from the functions above (add_step finds _max by name)
    _jit = numba.njit(cache=True, nogil=True)
    _max = _jit(_max)
    add_step = _jit(add_step)
