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
``P = [2 C/(s b^2), -1/(s^2 b^2), -||C||^2/b^2]`` (n, 2d+1), so a step is one mat-vec, one
``minimum`` and one ``exp`` into preallocated buffers, and a batch is one mat-mat.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RBFNetwork", "hypercube_centres", "PAPER_NODES", "PAPER_WIDTH", "PAPER_INPUT_DIM"]

PAPER_NODES = 150
"""Number of hidden nodes, Zhao et al. (2023) section 4.1."""
PAPER_WIDTH = 2.0
"""Gaussian width b, section 4.1 (called "variance" in the text)."""
PAPER_INPUT_DIM = 8
"""Dimension of zeta = [x1, x2, alpha_dot, u_d]."""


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
        self._feat_vec = np.empty(2 * d + 1)
        self._feat_vec[2 * d] = 1.0
        self._out = np.empty(c.shape[0])

    @property
    def features(self) -> np.ndarray:
        """The feature matrix ``P`` (n, 2d+1) of the module docstring (read-only view)."""
        view = self._features.view()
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

    def evaluate(self, zeta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``S(zeta)``, shape (n,), values in (0, 1].

        Parameters
        ----------
        zeta
            Input, shape (d,), in its physical units (see ``scale``).
        out
            Optional output buffer of shape (n,). If omitted, an internal buffer is
            reused: the returned array is overwritten by the next call (copy it to keep it).
        """
        d = self.dim
        f = self._feat_vec
        f[:d] = zeta
        np.multiply(f[:d], f[:d], out=f[d:2 * d])
        return self._from_features(f, out)

    def evaluate_values(self, zeta: tuple[float, ...],
                        out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`evaluate` for an input given as a tuple of ``d`` Python floats.

        The scalar hot path of the single-rig controller: the features are built in Python
        (no small-array numpy calls). Same buffer semantics as :meth:`evaluate`.
        """
        self._feat_vec[:-1] = zeta + tuple([z * z for z in zeta])
        return self._from_features(self._feat_vec, out)

    def _from_features(self, f: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        if out is None:
            out = self._out
        np.matmul(self._features, f, out=out)
        # The expansion can round to a tiny positive exponent at a centre; S <= 1 exactly.
        np.minimum(out, 0.0, out=out)
        np.exp(out, out=out)
        return out

    def evaluate_batch(self, zeta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``S`` for many inputs at once: shape (N, d) -> (N, n).

        Same features as :meth:`evaluate`, row by row (one mat-mat instead of N mat-vecs).
        ``out`` is an optional (N, n) buffer.
        """
        z = np.asarray(zeta, dtype=float)
        d = self.dim
        f = np.empty((z.shape[0], 2 * d + 1))
        f[:, :d] = z
        np.multiply(z, z, out=f[:, d:2 * d])
        f[:, 2 * d] = 1.0
        e = np.matmul(f, self._features.T, out=out)
        np.minimum(e, 0.0, out=e)
        np.exp(e, out=e)
        return e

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
