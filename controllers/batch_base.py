"""What the batched laws share: per-rig state columns and reference columns.

A batched law takes the states of N rigs as one (N, 4) array and returns ``u_d`` of shape
(N, 2). It works on (N,) columns with the scalar law's expressions in the scalar law's
order, so that each rig's output is the float the single-rig law gives for that rig.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.base import ControlOutput, Reference
from controllers.errors import NonFiniteOutput
from controllers.stepping import ARRAYS

__all__ = ["BatchOfLaw", "state_columns", "reference_columns", "check_rigs", "checked_rows"]


class BatchOfLaw:
    """A single-rig :class:`~controllers.stepping.SteppedLaw` run over ``n_rigs`` rigs.

    A subclass names its single-rig law in ``single`` (and its ``name``); the constructor
    builds that law, which validates and describes the gains, and each step runs that law's
    ``step`` on (N,) columns. The per-rig memory is ``state``, shape (N, len(state_fields)).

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
        self.gains = self.law.gains          # the single-rig law's gains dataclass
        self.model = model
        self.dt = self.law.dt
        self.n_rigs = check_rigs(n_rigs)
        self.state = np.zeros((self.n_rigs, len(self.law.state_fields)))

    def reset(self) -> None:
        """Every rig's memory back to 0."""
        self.state[...] = 0.0

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs: ``u_d`` (N, 2) and the single-rig law's diagnostics, one
        row per rig (each (N, n) or (N,)).

        Raises
        ------
        ValueError
            ``measured_state`` is not (N, 4).
        NonFiniteOutput
            A non-finite state or ``u_d`` (the message names the rig; nothing is committed).
        """
        n = self.n_rigs
        th, ps, thd, psd = state_columns(measured_state, n, self.name, t)
        u0, u1, diag, state = self.law.step(ARRAYS, th, ps, thd, psd,
                                            *reference_columns(reference),
                                            tuple(self.state.T))
        u = checked_rows(self.name, t, u0, u1)
        for j, column in enumerate(state):
            self.state[:, j] = column
        rows = np.empty((n, len(diag)))
        for j, column in enumerate(diag):
            rows[:, j] = column
        return ControlOutput(u, self.law.DIAGNOSTICS.unpack(rows))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready): the single-rig law's, and ``n_rigs``."""
        return {**self.law.describe(), "n_rigs": self.n_rigs}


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
