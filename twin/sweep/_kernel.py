"""The compiled common case of the sweep loop's safety layer and output errors (numba, the
``fast`` extra).

Every control step of :func:`twin.sweep.engine.run_samples` tests every rig's report
against its envelope, clamps every command to its rig's voltage limits and takes every
rig's output error: five, two and one numpy calls over the batch. :func:`inside`,
:func:`clamp` and :func:`errors` are the same in one pass each,
with numpy's floats (``np.maximum`` / ``np.minimum``: NaN kept; no fast-math); where numba
is absent the numpy calls run (``tests/test_batch_kernel.py`` holds them equal).
"""

from __future__ import annotations

import math

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "clamp", "errors", "inside"]

#: numba is installed: the sweep loop runs :func:`inside` and :func:`clamp` compiled.
AVAILABLE = numba is not None


def inside(x, lo, hi) -> bool:  # noqa: ANN001 - arrays
    """True if every rig's row of ``x`` (N, 4) is finite and its pitch ``x[:, 0]`` within
    ``[lo, hi]`` (N,), rad: the envelope's common case (else the per-rig test decides)."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            if not math.isfinite(x[i, j]):
                return False
        if not (x[i, 0] >= lo[i] and x[i, 0] <= hi[i]):
            return False
    return True


def clamp(u, lo, hi, out) -> None:  # noqa: ANN001 - arrays
    """``out = np.minimum(np.maximum(u, lo), hi)`` elementwise for (N, 2) arrays, V."""
    for i in range(u.shape[0]):
        for c in range(u.shape[1]):
            v = u[i, c]
            b = lo[i, c]
            v = v if (v >= b or v != v) else b          # np.maximum: NaN kept
            b = hi[i, c]
            out[i, c] = v if (v <= b or v != v) else b  # np.minimum: NaN kept


def errors(x, y_d, out) -> None:  # noqa: ANN001 - arrays
    """``out = x[:, :2] - y_d`` for the rigs' states ``x`` (N, 4) and a reference ``y_d``
    (2,) shared by every rig, rad: numpy's subtraction, without its broadcast of a (2,) row
    over N rows of a strided view (N inner loops of two: about 20 us at N = 1024)."""
    for i in range(x.shape[0]):
        out[i, 0] = x[i, 0] - y_d[0]
        out[i, 1] = x[i, 1] - y_d[1]


if AVAILABLE:
    _jit = numba.njit(cache=True, nogil=True)
    inside, clamp, errors = _jit(inside), _jit(clamp), _jit(errors)
