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

Hot path: :meth:`RBFNetwork.evaluate` uses ``||z - C||^2 = ||z||^2 - 2 C z + ||C||^2`` so a
step is one mat-vec, one dot and one ``exp`` into preallocated buffers.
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
        # Fold the scale into the projections: C_j . (z/s) = (C_j/s) . z.
        self._proj = (2.0 * inv_b2) * (c / s)            # (n, d)
        self._offset = -inv_b2 * np.sum(c * c, axis=1)   # (n,)
        self._w2 = inv_b2 / (s * s)                      # (d,): ||z/s||^2 / b^2 = w2 . z^2
        self._out = np.empty(c.shape[0])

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
        if out is None:
            out = self._out
        np.matmul(self._proj, zeta, out=out)
        out += self._offset - float(self._w2 @ (zeta * zeta))
        # The expansion can round to a tiny positive exponent at a centre; S <= 1 exactly.
        np.minimum(out, 0.0, out=out)
        np.exp(out, out=out)
        return out

    def evaluate_batch(self, zeta: np.ndarray) -> np.ndarray:
        """``S`` for many inputs at once: shape (N, d) -> (N, n).

        Same arithmetic as :meth:`evaluate` row by row.
        """
        z = np.asarray(zeta, dtype=float)
        e = z @ self._proj.T
        e += self._offset[None, :] - ((z * z) @ self._w2)[:, None]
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
