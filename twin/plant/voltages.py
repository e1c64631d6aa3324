"""Parsing of a voltage command [Vp, Vy], shared by the twin and the safety layer."""

from __future__ import annotations

import numpy as np

__all__ = ["voltage_pair"]


def voltage_pair(u_d: object) -> tuple[float, float]:
    """``u_d`` as two Python floats [Vp, Vy] (V), without judging their finiteness.

    A float64 array of shape (2,) takes a fast path (no small-array numpy calls).

    Raises
    ------
    ValueError
        If ``u_d`` does not hold exactly two numbers.
    """
    if type(u_d) is np.ndarray and u_d.shape == (2,):
        u0, u1 = u_d.tolist()
    else:
        u = np.asarray(u_d, dtype=float).reshape(-1)
        if u.shape != (2,):
            raise ValueError(f"u_d must have 2 elements [Vp, Vy], got shape {u.shape}")
        u0, u1 = u.tolist()
    return float(u0), float(u1)
