"""Barrier Lyapunov function of the output constraint, Zhao et al. (2023), eqs. (15), (20)-(22).

Per axis, ``V1_i = 1/2 log(k_a^2 / (k_a^2 - z1^2))`` (eq. 20) is finite only while
``|z1| < k_a``. Its gradient ``dV1_i/dz1 = z1 / (k_a^2 - z1^2)`` is the barrier term of the
control law (25)-(26). Lemma 2 (eq. 15) bounds the potential by the term times ``z1``:
``log(k_a^2/(k_a^2 - z1^2)) <= z1^2/(k_a^2 - z1^2)``.

Every function here checks the constraint *before* it divides, and raises
:class:`~controllers.errors.ConstraintBreach` instead of returning Inf or NaN.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import ConstraintBreach

__all__ = ["check_constraint", "blf_term", "blf_term_derivative", "blf_potential"]


def check_constraint(z1: np.ndarray, k_a: np.ndarray, t: float = float("nan")) -> None:
    """Raise :class:`ConstraintBreach` on the first axis with ``|z1_i| >= k_a_i``.

    Parameters
    ----------
    z1
        Tracking errors, rad, shape (2,).
    k_a
        Bounds, rad, shape (2,), positive.
    t
        Time for the error message, s.
    """
    for i in range(len(z1)):
        if abs(z1[i]) >= k_a[i]:
            raise ConstraintBreach(i, z1[i], k_a[i], t)


def blf_term(z1: np.ndarray, k_a: np.ndarray) -> np.ndarray:
    """Barrier term ``z1_i / (k_a_i^2 - z1_i^2)`` of eq. (26), 1/rad.

    Raises :class:`ConstraintBreach` if ``|z1_i| >= k_a_i``.
    """
    z1 = np.asarray(z1, dtype=float)
    k_a = np.asarray(k_a, dtype=float)
    check_constraint(z1, k_a)
    return z1 / (k_a * k_a - z1 * z1)


def blf_term_derivative(z1: np.ndarray, k_a: np.ndarray) -> np.ndarray:
    """``d/dz1 [z1/(k_a^2 - z1^2)] = (k_a^2 + z1^2)/(k_a^2 - z1^2)^2``, 1/rad^2.

    It is ``>= 1/k_a^2`` everywhere inside the constraint, so the term is strictly increasing.
    """
    z1 = np.asarray(z1, dtype=float)
    k_a = np.asarray(k_a, dtype=float)
    check_constraint(z1, k_a)
    d = k_a * k_a - z1 * z1
    return (k_a * k_a + z1 * z1) / (d * d)


def blf_potential(z1: np.ndarray, k_a: np.ndarray) -> float:
    """``V1 = 1/2 sum_i log(k_a_i^2/(k_a_i^2 - z1_i^2))`` of eq. (20), dimensionless."""
    z1 = np.asarray(z1, dtype=float)
    k_a = np.asarray(k_a, dtype=float)
    check_constraint(z1, k_a)
    # log1p form keeps precision for |z1| << k_a.
    return float(-0.5 * np.sum(np.log1p(-(z1 * z1) / (k_a * k_a))))
