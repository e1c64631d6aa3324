"""Optional compiled core of one ANNIBOCC step (numba); the numpy path is the reference.

Zhao et al. (2023), eqs. (16), (26), (27): the equations are those of
:mod:`controllers.annibocc_law` and :func:`controllers.model.eq7`, jitted from that one
source; the constants arrive as one named record (:class:`~controllers.annibocc_law.
LawConstants`). What is written here is only the fusion of the loops over the nodes: the
RBF exponent as the feature dot product ``P_j . [zeta, zeta*zeta, 1]`` (see
:mod:`controllers.rbf`) and the forward-Euler weight update ``W <- W * decay + S (gain
z2)^T``, so a step costs one call instead of about thirty numpy calls on tiny arrays.
Results agree with the numpy path to round-off (a test holds them to 1e-12). Install the
``fast`` extra (``pip install heli2dof[fast]``) to use it; without numba, :data:`AVAILABLE`
is False and the controller uses numpy.

:func:`batch_weight_update` is the weight update of :class:`controllers.BatchANNIBOCC`
fused into one pass over the (N, 2, n) weights (numpy needs four passes and a temporary).

Return codes of :func:`annibocc_step`: 0 done, 1 / 2 constraint breach on pitch / yaw (nothing
committed), 3 non-finite ``u_d`` (nothing committed), 4 non-finite measured state (nothing
committed, checked first).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.annibocc_law import control_input, lyapunov, tracking_errors
from controllers.model import eq7

__all__ = ["AVAILABLE", "annibocc_step", "batch_weight_update", "resolve_backend"]

#: ``exp(x)`` rounds to exactly 0.0 in float64 for ``x`` below about -745.13; below this
#: bound the kernels write 0.0 without calling ``exp`` (same value, no libm underflow path).
EXP_ZERO_BELOW = -746.0

try:  # optional dependency: the 'fast' extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None

if AVAILABLE:
    # The equations themselves, compiled from their one source.
    _jit = numba.njit(cache=True, nogil=True)
    _eq7 = _jit(eq7)
    _tracking_errors = _jit(tracking_errors)
    _control_input = _jit(control_input)
    _lyapunov = _jit(lyapunov)


def resolve_backend(backend: str) -> str:
    """``"numba"`` or ``"numpy"`` for a requested ``"auto" | "numpy" | "numba"``.

    Raises
    ------
    ValueError
        Unknown backend name.
    ImportError
        ``"numba"`` requested without numba installed.
    """
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
    if backend == "numba" and not AVAILABLE:
        raise ImportError("backend='numba' needs numba: pip install heli2dof[fast]")
    return "numba" if backend == "numba" or (backend == "auto" and AVAILABLE) else "numpy"


def _annibocc_step(th: float, ps: float, thd: float, psd: float, ydp: float, ydy: float,
                   vdp: float, vdy: float, adp: float, ady: float, consts: np.ndarray,
                   w: np.ndarray, feat_t: np.ndarray, s: np.ndarray, u_prev: np.ndarray,
                   diag: np.ndarray) -> int:  # pragma: no cover - compiled
    """One step in place: updates ``w``, ``u_prev``, fills ``s`` (S) and ``diag`` (17).

    ``consts`` is :meth:`LawConstants.record` (one record, read by field name). ``w`` holds
    the weights *transposed*, shape (2, n), C-contiguous (``ANNIBOCC.weights.T``).
    ``feat_t`` is the transposed feature matrix of :class:`controllers.rbf.RBFNetwork`,
    shape (17, n), C-contiguous, so that the exponent loop runs over contiguous node
    columns (LLVM vectorises it across nodes; each node's sum keeps its order).
    """
    if not (math.isfinite(th) and math.isfinite(ps) and math.isfinite(thd)
            and math.isfinite(psd)):
        return 4
    k = consts[0]
    z1p, alp, z2p, aldp = _tracking_errors(k.c1p, th, thd, ydp, vdp, adp)
    z1y, aly, z2y, aldy = _tracking_errors(k.c1y, ps, psd, ydy, vdy, ady)
    if abs(z1p) >= k.kap:
        diag[0] = z1p
        return 1
    if abs(z1y) >= k.kay:
        diag[1] = z1y
        return 2
    q0 = th
    q1 = ps
    q2 = thd
    q3 = psd
    q4 = aldp
    q5 = aldy
    q6 = u_prev[0]
    q7 = u_prev[1]
    r0 = q0 * q0
    r1 = q1 * q1
    r2 = q2 * q2
    r3 = q3 * q3
    r4 = q4 * q4
    r5 = q5 * q5
    r6 = q6 * q6
    r7 = q7 * q7
    n = w.shape[1]
    f = feat_t
    # Exponents P_j . [zeta, zeta*zeta, 1], summed left to right per node (no reordering).
    for j in range(n):
        s[j] = (f[0, j] * q0 + f[1, j] * q1 + f[2, j] * q2 + f[3, j] * q3 + f[4, j] * q4
                + f[5, j] * q5 + f[6, j] * q6 + f[7, j] * q7 + f[8, j] * r0 + f[9, j] * r1
                + f[10, j] * r2 + f[11, j] * r3 + f[12, j] * r4 + f[13, j] * r5
                + f[14, j] * r6 + f[15, j] * r7 + f[16, j])
    nnp = 0.0
    nny = 0.0
    for j in range(n):
        e = s[j]
        if e > 0.0:
            e = 0.0
        # exp(e) is exactly 0.0 below about -745.13; libm's underflow path costs twice a
        # normal exp, and the raw paper input puts every node there (exp(-2500)).
        sj = math.exp(e) if e > EXP_ZERO_BELOW else 0.0
        s[j] = sj
        nnp += sj * w[0, j]
        nny += sj * w[1, j]
    f0, f1, m00, m01, m10, m11 = _eq7(k, math.sin(th), math.cos(th), thd, psd)
    vp, vy, u0, u1 = _control_input(k, z1p, z1y, z2p, z2y, f0, f1, m00, m01, m10, m11,
                                    nnp, nny)
    if not (math.isfinite(u0) and math.isfinite(u1)):
        return 3
    bp = k.gain * z2p
    by = k.gain * z2y
    decay = k.decay
    wn2 = 0.0
    for j in range(n):
        w0 = w[0, j] * decay + s[j] * bp
        w1 = w[1, j] * decay + s[j] * by
        w[0, j] = w0
        w[1, j] = w1
        wn2 += w0 * w0 + w1 * w1
    u_prev[0] = u0
    u_prev[1] = u1
    w_norm = math.sqrt(wn2)
    diag[0] = z1p
    diag[1] = z1y
    diag[2] = z2p
    diag[3] = z2y
    diag[4] = alp
    diag[5] = aly
    diag[6] = aldp
    diag[7] = aldy
    diag[8] = vp
    diag[9] = vy
    diag[10] = nnp
    diag[11] = nny
    diag[12] = z1p / k.kap
    diag[13] = z1y / k.kay
    diag[14] = w_norm
    diag[15] = _lyapunov(k, z1p, z1y, z2p, z2y)
    diag[16] = 0.5 * w_norm * w_norm / k.gamma
    return 0


annibocc_step = (numba.njit(cache=True, nogil=True)(_annibocc_step) if AVAILABLE
                 else None)


def _batch_weight_update(wt: np.ndarray, s: np.ndarray, b: np.ndarray, decay: float,
                         w_norm: np.ndarray) -> None:  # pragma: no cover - compiled
    """``W <- W * decay + S b^T`` in place for every rig; ``w_norm`` gets ||W||_F per rig.

    ``wt`` (N, 2, n) weights (transposed), ``s`` (N, n) S(zeta), ``b`` (N, 2) the gains
    ``dt Gamma sign z2``. The same two products and one sum per weight as numpy's
    ``wt * decay + s * b`` (no fused multiply-add), so the weights agree bit for bit.
    """
    for r in range(wt.shape[0]):
        acc = 0.0
        for j in range(2):
            bj = b[r, j]
            for i in range(wt.shape[2]):
                w = wt[r, j, i] * decay + s[r, i] * bj
                wt[r, j, i] = w
                acc += w * w
        w_norm[r] = math.sqrt(acc)


batch_weight_update = (numba.njit(cache=True, nogil=True)(_batch_weight_update) if AVAILABLE
                       else None)
