"""Reference play operator of eq. (1) (Zhao et al. 2023), in numpy.

The twin itself realises backlash mechanically, as gear slack in the MJCF (see
``models/heli2dof.xml``). This operator is the *reference* that tests hold the MJCF
against, and may be used on the controller side for a backlash inverse.

Eq. (1), a play (hysteresis) operator with slope kappa and offsets B1 > 0 > B2::

    tau = kappa (u_d - B1)   while u_d rises on the upper line,
    tau = kappa (u_d - B2)   while u_d falls on the lower line,
    tau = tau(t-)            otherwise,

which in discrete time is ``tau_k = clip(tau_{k-1}, kappa (u_k - B1), kappa (u_k - B2))``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PlayOperator", "play"]


class PlayOperator:
    """Stateful, vectorised play operator (one channel per array element).

    Parameters
    ----------
    kappa
        Slope of both lines, 1 (V/V).
    B1, B2
        Upper (> 0) and lower (< 0) offsets, V.
    tau0
        Initial output, V (default 0).
    """

    def __init__(self, kappa: float, B1: float, B2: float, tau0: np.ndarray | float = 0.0):
        if not (kappa > 0 and B1 > 0 and B2 < 0):
            raise ValueError("play operator needs kappa > 0, B1 > 0, B2 < 0")
        self.kappa, self.B1, self.B2 = float(kappa), float(B1), float(B2)
        self.tau = np.array(tau0, dtype=float)

    def __call__(self, u_d: np.ndarray | float) -> np.ndarray:
        """Advance one sample with input ``u_d`` (V); return tau (V)."""
        u = np.asarray(u_d, dtype=float)
        self.tau = np.clip(self.tau, self.kappa * (u - self.B1), self.kappa * (u - self.B2))
        return self.tau.copy()


def play(u_d: np.ndarray, kappa: float, B1: float, B2: float, tau0: float = 0.0) -> np.ndarray:
    """Apply eq. (1) to a sampled signal ``u_d`` of shape (T,) or (T, C); V in, V out."""
    op = PlayOperator(kappa, B1, B2, np.zeros(np.shape(u_d)[1:]) + tau0)
    return np.stack([op(u) for u in np.asarray(u_d, dtype=float)])
