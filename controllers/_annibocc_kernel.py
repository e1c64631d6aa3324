"""Optional compiled ANNIBOCC step (numba): the law's functions, jitted, under the numpy path.

Zhao et al. (2023), eqs. (16), (26), (27). Every equation and rule of the step is one
function of :mod:`controllers.annibocc_law`, :mod:`controllers.rbf` or
:func:`controllers.model.eq7`, jitted here from that one source: the tracking errors, the
breach check, the activations' underflow rule and their ``exp`` (:func:`~controllers.rbf.
exp_split`), eq. (26), the weight update of eq. (27) and the 17 diagnostics in the order of
their layout; the constants arrive as one named record
(:class:`~controllers.annibocc_law.LawConstants`). What is written here is only the loops
over the nodes that fuse them: the exponent as the feature dot product ``P_j . [zeta,
zeta*zeta, 1]`` summed left to right with its activation (one loop with no reduction and no
jump, which LLVM vectorises: rbf's ``2**k`` compiled from the float's bits, not its table,
and the cut-off a select; 2.6 -> 1.4 us a rig on AMD EPYC, AVX2), ``W^T S``, the weight
update (vectorised) and its norm, so that a rig's step is one call instead of about thirty
numpy calls on tiny arrays. The batched step can leave out the diagnostics and the norm
(``full=False``: the sweep, which reads only ``u_d``); the rest is the same floats.

One rig's step is three functions (finite state, breach, output);
:func:`annibocc_step` runs them for one rig (the single-rig law) and
:func:`annibocc_batch_step` for N rigs (the batched law), each phase over every rig before
the next, so that an error on any rig commits nothing, and every rig of a batch gets bit for
bit what the single-rig kernel gives (the vectorised loop does per node the operations of
the scalar one, in the same order: no fast-math, no fused multiply-add). Against the numpy
path (rbf's ``exp_split`` and an ordered sum instead of numpy's SIMD ``exp`` and BLAS dot
products) they agree to round-off (tests hold them to 1e-12). Install the ``fast`` extra
(``pip install heli2dof[fast]``) to use it; without numba, :data:`AVAILABLE` is False and
the laws use numpy.

Return codes: 0 done, 1 / 2 constraint breach on pitch / yaw, 3 non-finite ``u_d``, 4
non-finite measured state (checked first); on any code but 0 nothing is committed. The
batched kernel also returns the rig.
"""

from __future__ import annotations

import math

from controllers._jit_cache import keyed, source_digest
from controllers.annibocc_law import (
    breached,
    control_input,
    diagnostics,
    lyapunov,
    tracking_errors,
    updated_weights,
)
from controllers.model import eq7
from controllers.rbf import activation, exp_split, pow2

__all__ = ["AVAILABLE", "annibocc_step", "annibocc_batch_step", "reference_rows",
           "resolve_backend", "entry_point"]

try:  # optional dependency: the 'fast' extra
    import numba
    import numba.extending
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None
#: ``2**52 + 1023``: added to an integer-valued ``k``, its float's low bits are ``k + 1023``.
_POW2_BIAS = 4503599627371519.0

#: The files the compiled step is built from. numba's cache keys a function on its own file
#: only, and the step's entries hold these files' functions compiled in: every cached
#: function here is keyed on their digest too (:mod:`controllers._jit_cache`), so an edit of
#: any of them (rbf's ``activation``, eq. (7), ...) recompiles the step.
SOURCES = (__name__, "controllers.annibocc_law", "controllers.model", "controllers.rbf")

if AVAILABLE:
    _DIGEST = source_digest(*SOURCES)

    def _jit(func, **options):  # noqa: ANN001, ANN202 - a function, its dispatcher
        """``numba.njit(cache=True, nogil=True)`` keyed on :data:`SOURCES`' digest."""
        return numba.njit(cache=True, nogil=True, **options)(keyed(func, _DIGEST))

    # The equations and rules themselves, compiled from their one source.
    (_eq7, _tracking_errors, _breached, _control_input, _updated_weights, _lyapunov,
     _diagnostics) = map(_jit, (eq7, tracking_errors, breached, control_input,
                                updated_weights, lyapunov, diagnostics))
    # rbf's exp, compiled where activation calls it. Its one division cannot be by zero
    # (2 - c > 1.6): numpy's error model leaves out Python's zero-division branch, which
    # would keep LLVM from vectorising the activations' loop across the nodes.
    numba.extending.register_jitable(error_model="numpy")(exp_split)

    @numba.extending.intrinsic
    def _float_bits(typingctx, x):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
        """The bits of a float64 as an int64 (LLVM's bitcast: no instruction)."""
        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            return builder.bitcast(args[0], context.get_value_type(numba.types.int64))
        return numba.types.int64(numba.types.float64), codegen

    @numba.extending.intrinsic
    def _bits_float(typingctx, x):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
        """The float64 of an int64's bits (LLVM's bitcast: no instruction)."""
        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            return builder.bitcast(args[0], context.get_value_type(numba.types.float64))
        return numba.types.float64(numba.types.int64), codegen

    @numba.extending.overload(pow2, jit_options={"error_model": "numpy"})
    def _pow2(k):  # noqa: ANN001, ANN202 - numba's overload protocol
        """rbf's ``2**k`` compiled without its table: ``k + 2**52 + 1023`` holds ``k +
        1023`` in its low mantissa bits (exact for ``-1022 <= k <= 0``), shifted into the
        exponent field. The same float as the table's entry (``tests/test_batch_kernel.py``),
        and a table load (an indexed gather a node) no longer keeps the activations' loop
        from vectorising."""
        def impl(k):  # noqa: ANN001, ANN202
            return _bits_float(_float_bits(k + _POW2_BIAS) << 52)
        return impl

    _activation = _jit(activation, error_model="numpy")
else:  # pragma: no cover - exercised where numba is absent
    _jit = None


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


def entry_point(dispatcher: object, *args: object) -> object:
    """The compiled overload of the jitted ``dispatcher`` for the types of ``args``
    (compiled, or loaded from the cache, now): a callable that takes arguments of exactly
    those types and skips the dispatcher's type resolution of every argument on each call
    (the single-rig step's 16 arguments: about a fifth of its call). The caller keeps the
    types: another type is unboxed as the compiled one's, unchecked.
    """
    sig = tuple(numba.typeof(a) for a in args)
    return dispatcher.compile(sig)  # type: ignore[attr-defined]


def _finite(th, ps, thd, psd):  # pragma: no cover - compiled
    """The measured state is finite."""
    return (math.isfinite(th) and math.isfinite(ps) and math.isfinite(thd)
            and math.isfinite(psd))


def _breach(k, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady):  # pragma: no cover
    """Code 1 / 2 (breach on pitch / yaw) or 0 for one rig."""
    z1p = _tracking_errors(k.c1p, th, thd, ydp, vdp, adp)[0]
    z1y = _tracking_errors(k.c1y, ps, psd, ydy, vdy, ady)[0]
    bp, by = _breached(k, z1p, z1y)
    return 1 if bp else (2 if by else 0)


def _activations(f, q0, q1, q2, q3, q4, q5, q6, q7, s):  # pragma: no cover - compiled
    """``s_j = activation(P_j . [zeta, zeta*zeta, 1])`` of ``zeta = q0..q7``, the exponent
    summed left to right; its own function, with no reduction across the nodes, so that
    LLVM vectorises the loop (the exponents and rbf's ``exp`` alike) across them."""
    r0, r1, r2, r3 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    r4, r5, r6, r7 = q4 * q4, q5 * q5, q6 * q6, q7 * q7
    for j in range(s.shape[0]):
        s[j] = _activation(
            f[0, j] * q0 + f[1, j] * q1 + f[2, j] * q2 + f[3, j] * q3 + f[4, j] * q4
            + f[5, j] * q5 + f[6, j] * q6 + f[7, j] * q7 + f[8, j] * r0 + f[9, j] * r1
            + f[10, j] * r2 + f[11, j] * r3 + f[12, j] * r4 + f[13, j] * r5
            + f[14, j] * r6 + f[15, j] * r7 + f[16, j])


def _output(k, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, w, feat_t, s, u_prev,
            w_next, u_next, diag, full):  # pragma: no cover - compiled
    """One rig up to its commit: S into ``s``, W(k+1) into ``w_next``, ``u_d`` into
    ``u_next``, the diagnostics into ``diag`` (``full``; else neither they nor the weights'
    norm are computed, and ``diag`` is not touched); False if ``u_d`` is not finite (then
    only ``s`` is written). ``w_next`` may be ``w`` and ``u_next`` ``u_prev`` (in place):
    each is written after its old value is read.

    ``w`` holds the weights transposed (2, n); ``feat_t`` is the network's transposed
    feature matrix (2d+1, n), so that the exponent loop runs over contiguous node columns
    (LLVM vectorises it across nodes; each node's sum keeps its left-to-right order). The
    loops that sum over the nodes (``W^T S``, the norm) stay in order (no fast-math).
    """
    z1p, alp, z2p, aldp = _tracking_errors(k.c1p, th, thd, ydp, vdp, adp)
    z1y, aly, z2y, aldy = _tracking_errors(k.c1y, ps, psd, ydy, vdy, ady)
    _activations(feat_t, th, ps, thd, psd, aldp, aldy, u_prev[0], u_prev[1], s)
    n = w.shape[1]
    nnp = 0.0
    nny = 0.0
    for j in range(n):
        sj = s[j]
        if sj != 0.0:   # a zero term adds nothing (the raw paper input: every term)
            nnp += sj * w[0, j]
            nny += sj * w[1, j]
    f0, f1, m00, m01, m10, m11 = _eq7(k, math.sin(th), math.cos(th), thd, psd)
    vp, vy, u0, u1 = _control_input(k, z1p, z1y, z2p, z2y, f0, f1, m00, m01, m10, m11,
                                    nnp, nny)
    if not (math.isfinite(u0) and math.isfinite(u1)):
        return False
    bp = k.gain * z2p
    by = k.gain * z2y
    decay = k.decay
    for j in range(n):   # no reduction in it: vectorised
        w_next[0, j] = _updated_weights(decay, w[0, j], s[j], bp)
        w_next[1, j] = _updated_weights(decay, w[1, j], s[j], by)
    if full:
        wn2 = 0.0
        for j in range(n):   # the norm of W(k+1), summed in node order
            w0 = w_next[0, j]
            w1 = w_next[1, j]
            wn2 += w0 * w0 + w1 * w1
        values = _diagnostics(k, z1p, z1y, z2p, z2y, alp, aly, aldp, aldy, vp, vy, nnp,
                              nny, math.sqrt(wn2), _lyapunov(k, z1p, z1y, z2p, z2y))
        for i in range(len(values)):
            diag[i] = values[i]
    u_next[0] = u0
    u_next[1] = u1
    return True


def _annibocc_step(th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, consts, w, feat_t, s,
                   u_prev, diag):  # pragma: no cover - compiled
    """One rig's step in place: W (2, n), ``u_prev`` (2,), S into ``s`` (n,), the
    diagnostics into ``diag`` (17,); ``consts`` is :meth:`LawConstants.record`. The return
    code. With one rig, :func:`_output` writes W(k+1) and ``u_d`` in place (nothing can fail
    after it writes them), so there is nothing to commit."""
    if not _finite(th, ps, thd, psd):
        return 4
    k = consts[0]
    code = _breach(k, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady)
    if code:
        return code
    if not _output(k, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp, ady, w, feat_t, s, u_prev,
                   w, u_prev, diag, True):
        return 3
    return 0


def _annibocc_batch_step(x, yd, vd, ad, consts, wt, feat_t, s, u_prev, w_next, u_next,
                         diag, full):  # pragma: no cover - compiled
    """N rigs' steps: states ``x`` (N, 4), reference rows ``yd, vd, ad`` (N, 2), weights
    ``wt`` and scratch ``w_next`` (N, 2, n), S (N, n), ``u_prev``, ``u_next`` (N, 2),
    ``diag`` (N, 17: written if ``full``, else untouched and may be (N, 0)); W(k+1) is left
    in ``w_next`` for the caller to swap in. Each phase (finite state, breach, output) runs
    over every rig before the next. ``(code, rig)``."""
    k = consts[0]
    n = x.shape[0]
    for r in range(n):
        if not _finite(x[r, 0], x[r, 1], x[r, 2], x[r, 3]):
            return 4, r
    for r in range(n):
        code = _breach(k, x[r, 0], x[r, 1], x[r, 2], x[r, 3], yd[r, 0], yd[r, 1], vd[r, 0],
                       vd[r, 1], ad[r, 0], ad[r, 1])
        if code:
            return code, r
    for r in range(n):
        if not _output(k, x[r, 0], x[r, 1], x[r, 2], x[r, 3], yd[r, 0], yd[r, 1], vd[r, 0],
                       vd[r, 1], ad[r, 0], ad[r, 1], wt[r], feat_t, s[r], u_prev[r],
                       w_next[r], u_next[r], diag[r], full):
            return 3, r
    u_prev[:, :] = u_next   # the caller swaps wt and w_next (no copy of the weights)
    return 0, -1


def reference_rows(rows, y_d, yd_dot, yd_ddot) -> None:  # noqa: ANN001 - arrays
    """``rows[0], rows[1], rows[2] = y_d, yd_dot, yd_ddot`` for a reference shared by every
    rig (each (2,)) into the batched step's (3, N, 2) rows: the same floats, copied. numpy's
    broadcast of a (2,) row over N rows runs N inner loops of two elements (about 10 us a
    row at N = 1024), this one loop."""
    for r in range(rows.shape[1]):
        rows[0, r, 0] = y_d[0]
        rows[0, r, 1] = y_d[1]
        rows[1, r, 0] = yd_dot[0]
        rows[1, r, 1] = yd_dot[1]
        rows[2, r, 0] = yd_ddot[0]
        rows[2, r, 1] = yd_ddot[1]


if AVAILABLE:   # the fused loops, compiled (the step functions find each other by name)
    _finite, _activations, _breach, _output, annibocc_step, annibocc_batch_step = map(
        _jit, (_finite, _activations, _breach, _output, _annibocc_step, _annibocc_batch_step))
    reference_rows = _jit(reference_rows)
else:  # pragma: no cover - exercised where numba is absent
    annibocc_step = annibocc_batch_step = None
