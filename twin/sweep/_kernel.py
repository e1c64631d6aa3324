"""The compiled common case of the sweep loop's safety layer (numba, the ``fast`` extra).

Every control step of :func:`twin.sweep.engine.run_samples` tests every rig's report
against its envelope and clamps every command to its rig's voltage limits: five and two
numpy calls over the batch. :func:`inside` and :func:`clamp` are the same in one pass each,
with numpy's floats (``np.maximum`` / ``np.minimum``: NaN kept; no fast-math); where numba
is absent the numpy calls run (``tests/test_batch_kernel.py`` holds them equal).
"""

from __future__ import annotations

import math

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["AVAILABLE", "clamp", "inside"]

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


if AVAILABLE:
    _jit = numba.njit(cache=True, nogil=True)
    inside, clamp = _jit(inside), _jit(clamp)
