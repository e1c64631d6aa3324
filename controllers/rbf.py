"""Gaussian radial-basis-function network, Zhao et al. (2023), eqs. (13)-(14).

``S_j(zeta) = exp(-||zeta/scale - C_j||^2 / b^2)`` for nodes ``j = 1..n``; the network
output is ``W^T S(zeta)``. The paper (section 4.1) uses n = 150 nodes whose centre
coordinates are "either 1 or -1" in the 8-dimensional input ``zeta = [x1, x2, alpha_dot,
u_d]`` and width b = 2. The paper does not say *which* 150 of the 2^8 = 256 hypercube
vertices; :func:`hypercube_centres` picks them deterministically (evenly strided vertex
indices ``floor(j * 2^d / n)``, coordinate ``k`` of vertex index ``v`` is ``+1`` if bit ``k``
of ``v`` is set, else ``-1``), or at random from a passed-in generator.

Input normalisation (``scale``) is an option the paper does not have: with ``scale = 1`` the
network is the printed one.

Hot path: ``-||z/s - C_j||^2 / b^2 = P_j . [z, z*z, 1]`` with the fixed feature matrix
``P = [2 C/(s b^2), -1/(s^2 b^2), -||C||^2/b^2]`` (n, 2d+1): the exponents of a rig are one
vector-matrix product (:meth:`RBFNetwork.exponents`), computed rig by rig even in a batch, so
that a rig's S is the same floats whatever the batch around it (a BLAS matrix-matrix product
rounds a row differently with the number of rows).

Underflow: one rule for every path (:func:`activations` on arrays, :func:`activation` on one
float for the compiled step), ``S_j = exp(clip(e_j, EXP_CUTOFF, 0)) - exp(EXP_CUTOFF)``:

- ``e_j <= EXP_CUTOFF = -700`` gives exactly 0. Below about -708, ``exp`` returns subnormals
  and numpy's SIMD ``exp`` takes a scalar slow path that costs 7-40x; below -745 libm's
  underflow path costs twice a normal ``exp``; the raw paper input puts every node at
  ``exp(-2500)``. What is dropped is below ``exp(-700) = 1e-304``;
- above the cut-off ``S_j`` is ``exp(e_j)`` less ``1e-304``, which leaves every
  ``S_j > 1e-288`` bit for bit unchanged;
- a rounded positive exponent (at a centre) is clipped to 0, so ``S_j <= 1``.

The ``exp`` of each path: numpy's (SIMD) ``exp`` for :func:`activations` (the numpy backend,
single rig and batch alike), and for the compiled step :func:`exp_split`, an ``exp`` written
here in plain float arithmetic (fdlibm's ``e_exp.c``: ``x = k ln2 + r``, ``|r| <= ln2/2``, a
rational approximation of ``exp(r)``; ``2**k`` exact, :func:`pow2`), with no call and no
branch, so that the compiler vectorises it across the nodes and a rig's activations are the
same floats whether it is stepped alone or in a batch of any size. On ``[EXP_CUTOFF, 0]`` it
is within 1 ulp of the exact ``exp``: on 1.3e7 points of ``[EXP_CUTOFF, 0]`` (uniform, near 0
and log-spaced to -1e-20) at most 0.89 ulp off, 91 % correctly rounded (numpy 2.4's SIMD
``exp``: 0.72 ulp, 95 %; glibc's: 0.51 ulp, 99.9 %), measured against ``numpy.longdouble``
(x87 extended); ``tests/test_controllers_blf_rbf.py`` holds it to 1 ulp.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["RBFNetwork", "hypercube_centres", "activation", "activations", "exp_split", "pow2",
           "PAPER_NODES", "PAPER_WIDTH", "PAPER_INPUT_DIM", "EXP_CUTOFF"]

PAPER_NODES = 150
"""Number of hidden nodes, Zhao et al. (2023) section 4.1."""
PAPER_WIDTH = 2.0
"""Gaussian width b, section 4.1 (called "variance" in the text)."""
PAPER_INPUT_DIM = 8
"""Dimension of zeta = [x1, x2, alpha_dot, u_d]."""
EXP_CUTOFF = -700.0
"""Exponents at or below this give ``S_j = 0`` exactly (the underflow rule above)."""
EXP_CUTOFF_VALUE = float(np.exp(EXP_CUTOFF))
"""``exp(EXP_CUTOFF)`` (1e-304), subtracted from every activation."""


def activations(e: np.ndarray) -> np.ndarray:
    """The activations of exponents ``e`` in place, by the underflow rule above; returns ``e``."""
    np.maximum(e, EXP_CUTOFF, out=e)     # clip(e, EXP_CUTOFF, 0) as two ufuncs: NaN stays NaN
    np.minimum(e, 0.0, out=e)
    np.exp(e, out=e)
    np.subtract(e, EXP_CUTOFF_VALUE, out=e)
    return e


# exp(x) for EXP_CUTOFF <= x <= 0 (fdlibm e_exp.c, Sun Microsystems, 1993: its constants)
_LN2_HI = 6.93147180369123816490e-01    # ln 2, high 21 bits: k * _LN2_HI exact for |k| < 2^11
_LN2_LO = 1.90821492927058770002e-10    # ln 2 - _LN2_HI
_INV_LN2 = 1.44269504088896338700e+00
_P1 = 1.66666666666666019037e-01        # Remez fit of r (e^r + 1) / (e^r - 1) on |r| <= ln2/2
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_ROUND = 6755399441055744.0             # 1.5 * 2^52: (u + _ROUND) - _ROUND rounds u to integer
POW2_NEG = np.ldexp(1.0, -np.arange(1023))
"""``2**-i`` for ``i = 0..1022`` (exact, all normal): the scale of :func:`activation`."""


def exp_split(x: Any) -> tuple[Any, Any]:
    """``exp(x) = y * 2**k`` for ``EXP_CUTOFF <= x <= 0`` (floats or arrays, element-wise):
    ``(y, k)`` with ``k`` an integer-valued float, ``y`` in about [0.7, 1.42].

    Plain float arithmetic, no call and no branch (see the module docstring); ``y * 2**k``
    is exact (a normal result scaled by a power of two), so ``exp`` is ``y`` rounded once,
    within 1 ulp."""
    k = (x * _INV_LN2 + _ROUND) - _ROUND     # nearest integer to x / ln 2
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    return 1.0 - ((lo - (r * c) / (2.0 - c)) - hi), k


def pow2(k: float) -> float:
    """``2**k`` for an integer-valued float ``k`` in [-1022, 0] (exact: a normal power of
    two), from :data:`POW2_NEG`. The compiled step has its own form of it, the same floats
    without a table (:mod:`controllers._annibocc_kernel`), so that its loop vectorises."""
    return POW2_NEG[int(-k)]


def activation(e: float) -> float:
    """The activation of one exponent by the same rule, with :func:`exp_split`'s ``exp``
    (the compiled step's: it vectorises; numpy's SIMD ``exp`` of :func:`activations` can
    differ from it by one unit in the last place). The ``exp`` of the exponent clipped to
    ``[EXP_CUTOFF, 0]`` (NaN to the cut-off) is taken for every ``e`` and dropped at or
    below the cut-off (NaN included): no branch, so that the compiled loop over the nodes is
    a select a node, not a jump (a jump that each node takes its own way costs the compiled
    step more than the ``exp`` itself, and keeps the loop from vectorising)."""
    y, k = exp_split(min(e if e > EXP_CUTOFF else EXP_CUTOFF, 0.0))
    s = y * pow2(k) - EXP_CUTOFF_VALUE
    return s if e > EXP_CUTOFF else 0.0


def hypercube_centres(n: int = PAPER_NODES, dim: int = PAPER_INPUT_DIM,
                      rng: np.random.Generator | None = None) -> np.ndarray:
    """``n`` distinct vertices of the hypercube ``{-1, +1}^dim``.

    Parameters
    ----------
    n
        Number of centres, ``1 <= n <= 2**dim``.
    dim
        Input dimension.
    rng
        If given, the vertices are drawn without replacement from it; otherwise the
        deterministic evenly strided choice of the module docstring is used.

    Returns
    -------
    numpy.ndarray
        Centres, shape (n, dim), entries +-1.
    """
    total = 2**dim
    if not 1 <= n <= total:
        raise ValueError(f"n must be in [1, {total}] for dim={dim}, got {n}")
    if rng is None:
        index = (np.arange(n, dtype=np.int64) * total) // n
    else:
        index = np.sort(rng.choice(total, size=n, replace=False))
    bits = (index[:, None] >> np.arange(dim)[None, :]) & 1
    return 2.0 * bits - 1.0


class RBFNetwork:
    """Basis-function vector ``S(zeta)`` of eq. (14).

    Parameters
    ----------
    centres
        Node centres C, shape (n, d), in normalised input units.
    width
        Gaussian width b, same units as the normalised input.
    scale
        Per-component input scale, shape (d,) or scalar: the Gaussians see ``zeta / scale``.
        ``1`` (default) is the paper's network.
    """

    def __init__(self, centres: np.ndarray, width: float = PAPER_WIDTH,
                 scale: np.ndarray | float = 1.0) -> None:
        c = np.array(centres, dtype=float)
        if c.ndim != 2:
            raise ValueError(f"centres must have shape (n, d), got {c.shape}")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width}")
        s = np.broadcast_to(np.asarray(scale, dtype=float), (c.shape[1],)).copy()
        if np.any(s <= 0) or not np.all(np.isfinite(s)):
            raise ValueError(f"scale must be positive and finite, got {s}")
        self.centres = c
        self.width = float(width)
        self.scale = s
        inv_b2 = 1.0 / self.width**2
        d = c.shape[1]
        # Feature matrix: exponent_j = P_j . [z, z*z, 1] (the scale folded in).
        self._features = np.empty((c.shape[0], 2 * d + 1))
        self._features[:, :d] = (2.0 * inv_b2) * (c / s)
        self._features[:, d:2 * d] = -inv_b2 / (s * s)
        self._features[:, 2 * d] = -inv_b2 * np.sum(c * c, axis=1)
        self._features_t = np.ascontiguousarray(self._features.T)   # (2d+1, n)

    @property
    def features(self) -> np.ndarray:
        """The feature matrix ``P`` (n, 2d+1) of the module docstring (read-only view)."""
        view = self._features.view()
        view.flags.writeable = False
        return view

    @property
    def features_t(self) -> np.ndarray:
        """``P`` transposed, (2d+1, n), C-contiguous (read-only view)."""
        view = self._features_t.view()
        view.flags.writeable = False
        return view

    @property
    def n(self) -> int:
        """Number of nodes."""
        return self.centres.shape[0]

    @property
    def dim(self) -> int:
        """Input dimension."""
        return self.centres.shape[1]

    def exponents(self, features: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The exponents ``P_j . f`` of rows of features ``[zeta, zeta*zeta, 1]``, given as
        (N, 1, 2d+1) -> ``out`` (N, 1, n): one vector-matrix product per row (see the module
        docstring). Returns ``out``."""
        return np.matmul(features, self._features_t, out=out)

    def features_of(self, zeta: np.ndarray) -> np.ndarray:
        """``[zeta, zeta*zeta, 1]`` of inputs (N, d) (physical units): (N, 2d+1)."""
        z = np.asarray(zeta, dtype=float)
        d = self.dim
        f = np.empty((z.shape[0], 2 * d + 1))
        f[:, :d] = z
        np.multiply(z, z, out=f[:, d:2 * d])
        f[:, 2 * d] = 1.0
        return f

    def evaluate(self, zeta: np.ndarray) -> np.ndarray:
        """``S(zeta)``, shape (n,), values in [0, 1], for one input of shape (d,) in its
        physical units (see ``scale``)."""
        return self.evaluate_batch(np.asarray(zeta, dtype=float)[None, :])[0]

    def evaluate_batch(self, zeta: np.ndarray) -> np.ndarray:
        """``S`` for many inputs at once: shape (N, d) -> (N, n), row by row as
        :meth:`exponents`, with the underflow rule of :func:`activations`."""
        f = self.features_of(zeta)
        out = np.empty((f.shape[0], self.n))
        self.exponents(f[:, None, :], out[:, None, :])
        return activations(out)

    def describe(self) -> dict[str, object]:
        """Settings for recording metadata (centres summarised by a checksum)."""
        return {
            "nodes": self.n,
            "input_dim": self.dim,
            "width": self.width,
            "scale": self.scale.tolist(),
            "centres_sum_of_index": float(np.sum((self.centres > 0) * (2.0 ** np.arange(
                self.dim))[None, :])),
        }
