"""What the batched laws share: per-rig state columns and reference columns.

A batched law takes the states of N rigs as one (N, 4) array and returns ``u_d`` of shape
(N, 2). It works on (N,) columns with the scalar law's expressions in the scalar law's
order, so that each rig's output is the float the single-rig law gives for that rig.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import Reference
from controllers.errors import NonFiniteOutput

__all__ = ["state_columns", "reference_columns", "check_rigs", "checked_rows"]


class BatchOfLaw:
    """A single-rig law run over ``n_rigs`` rigs: the part every batched baseline shares.

    A subclass names its single-rig law in ``single``; the constructor builds that law, which
    validates and describes the gains, and the subclass adds its per-rig state after
    ``super().__init__``.

    Parameters
    ----------
    model
        Nominal model shared by all rigs.
    dt
        Control period, s.
    n_rigs
        Number of rigs N.
    **gains
        Keywords of the single-rig law ``single``.
    """

    single: type
    name: str

    def __init__(self, model: Any, dt: float, n_rigs: int, **gains: Any) -> None:
        self.law = self.single(model, dt, **gains)
        self.model = model
        self.dt = self.law.dt
        self.n_rigs = check_rigs(n_rigs)


def check_rigs(n_rigs: int) -> int:
    """Validate a number of rigs (>= 1)."""
    n = int(n_rigs)
    if n < 1:
        raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
    return n


def state_columns(measured_state: np.ndarray, n_rigs: int, name: str,
                  t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The four (N,) columns theta, psi, theta_dot, psi_dot of an (N, 4) state array.

    Raises
    ------
    ValueError
        Wrong shape.
    NonFiniteOutput
        A NaN/Inf entry (``what="measured_state"``).
    """
    x = np.asarray(measured_state, dtype=float)
    if x.shape != (n_rigs, 4):
        raise ValueError(f"measured_state must have shape ({n_rigs}, 4), got {x.shape}")
    if not np.isfinite(x).all():
        raise NonFiniteOutput(name, "measured_state", t)
    return x[:, 0], x[:, 1], x[:, 2], x[:, 3]


def reference_columns(reference: Reference) -> tuple[np.ndarray, ...]:
    """``(yd_p, yd_y, vd_p, vd_y, ad_p, ad_y)``: floats for a shared (2,) reference, (N,)
    columns for a per-rig (N, 2) one."""
    out = []
    for arr in (reference.y_d, reference.yd_dot, reference.yd_ddot):
        a = np.asarray(arr, dtype=float)
        out += [a[..., 0], a[..., 1]]
    return tuple(out)


def checked_rows(name: str, t: float, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """``u_d`` (N, 2) from its two columns; :class:`NonFiniteOutput` if any entry is not
    finite (the message names the first such rig)."""
    u = np.stack([u0, u1], axis=1)
    bad = ~np.isfinite(u).all(axis=1)
    if bad.any():
        raise NonFiniteOutput(name, f"u_d of rig {int(np.flatnonzero(bad)[0])}", t)
    return u
