"""The plant's equations and derived quantities, one home per structure.

Validation (the independent qacc references), calibration (its equation-error start and its
messages), :class:`~twin.plant.twin.Twin` and :class:`~twin.plant.batch.BatchTwin` read
these rather than writing them again:

* :func:`arm_radius`: the centre of mass's horizontal radius r and dr/dtheta;
* :func:`pitch_inertia`, :func:`yaw_inertia`: each structure's inertia about the hinges;
* :func:`pitch_inertia_formula`: how that inertia is made, for messages;
* :func:`rate_filter_gain`: the discrete gain of the encoder-rate filter w s / (s + w);
* :func:`ideal_accel`: the ideal structure's extended eqs. (4)-(5), with h and Coulomb.

The physical structure's equations of motion are MuJoCo's (rigid bodies and rotors); its
independent Lagrangian lives in :mod:`twin.plant.validation` (``physical_accel``), which
is the reference that holds MuJoCo to them, and so must not share MuJoCo's model.
"""

from __future__ import annotations

import math

import numpy as np

from twin.plant.params import ROTOR_MASS, HeliParams

__all__ = ["arm_radius", "pitch_inertia", "yaw_inertia", "pitch_inertia_formula",
           "rate_filter_gain", "ideal_accel"]


def arm_radius(p: HeliParams, theta: float | np.ndarray) -> tuple:
    """``(r, r')``: the horizontal radius ``L cos(theta) + h sin(theta)`` of the centre of
    mass (at (L, 0, -h) in the beam frame) and its derivative ``h cos(theta) - L sin(theta)``."""
    c, s = np.cos(theta), np.sin(theta)
    return p.L * c + p.h * s, p.h * c - p.L * s


def pitch_inertia(p: HeliParams) -> float:
    """The rig's inertia about the pitch hinge, kg m^2 (constant in both structures).

    Ideal: ``Jp + m (L^2 + h^2)``. Physical: the hinge's ``Jp``, the beam's ``beam_iyy``
    about its centre of mass (the tilt turns the principal axes about this one), the
    parallel-axis ``m (L^2 + h^2)``, and the rotors: the main rotor's transverse ``I/2``,
    the tail rotor's whole ``I`` (it spins about the pitch axis) and their point masses.
    """
    j = p.Jp + p.m * (p.L**2 + p.h**2)
    if p.physical:
        j += (p.beam_iyy + 0.5 * p.rotor_inertia_pitch + p.rotor_inertia_yaw
              + ROTOR_MASS * (p.rotor_arm_pitch**2 + p.rotor_arm_yaw**2))
    return j


def yaw_inertia(p: HeliParams, theta: float | np.ndarray) -> float | np.ndarray:
    """The rig's inertia about the yaw axis at pitch ``theta``, kg m^2.

    Ideal: ``Jy + m r^2`` (:func:`arm_radius`). Physical: the beam's principal inertia
    turned with the pitch and ``beam_tilt`` (``ixx sin^2 + izz cos^2`` of theta + tilt), the
    rotors' (the main rotor's spin inertia about the beam's normal, the tail's transverse
    ``I/2``, their point masses at the arms' radius) and ``m r^2``.
    """
    r, _ = arm_radius(p, theta)
    j = p.Jy + p.m * r**2
    if p.physical:
        a = np.asarray(theta) + p.beam_tilt
        ip, iy = p.rotor_inertia_pitch, p.rotor_inertia_yaw
        c2 = np.cos(theta) ** 2
        j = (j + p.beam_ixx * np.sin(a) ** 2 + p.beam_izz * np.cos(a) ** 2
             + 0.5 * ip * (1.0 + c2) + 0.5 * iy
             + ROTOR_MASS * (p.rotor_arm_pitch**2 + p.rotor_arm_yaw**2) * c2)
    return j


def pitch_inertia_formula(p: HeliParams) -> str:
    """How :func:`pitch_inertia` is made on ``p``'s structure, for messages."""
    if p.physical:
        return "Jp + beam_iyy + m (L^2 + h^2) + the rotors"
    return "Jp + m (L^2 + h^2)"


def rate_filter_gain(p: HeliParams, period: float) -> float:
    """The encoder-rate filter's gain per sample: the discrete first-order low-pass
    ``1 - exp(-w T)`` of ``w s / (s + w)`` at sample period ``T``; 1 without a cutoff."""
    wf = p.rate_filter_rad_s
    return 1.0 if wf is None else 1.0 - math.exp(-wf * period)


def ideal_accel(p: HeliParams, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """[theta_ddot, psi_ddot] of the ideal structure's extended plant (rad/s^2), for ``x2``
    clear of zero (single-valued dry friction).

    The point mass m sits at (L, 0, -h) in the pitch frame, with r, r' of
    :func:`arm_radius`::

        (Jp + m (L^2 + h^2)) theta'' = Kpp Vp + Kpy Vy - m g (L cos + h sin) - Dp theta'
                                       - Cp sgn(theta') + m r r' psi'^2
        (Jy + m r^2) psi'' = Kyp Vp + Kyy Vy - Dy psi' - Cy sgn(psi') - 2 m r r' theta' psi'

    With h = Cp = Cy = 0 these are eqs. (4)-(5).
    """
    th = float(x1[0])   # the yaw angle does not enter
    dth, dps = float(x2[0]), float(x2[1])
    vp, vy = float(tau[0]), float(tau[1])
    r, dr = arm_radius(p, th)
    pitch = (p.Kpp * vp + p.Kpy * vy - p.m * p.g * r - p.Dp * dth
             - p.coulomb_pitch * np.sign(dth) + p.m * r * dr * dps**2)
    yaw = (p.Kyp * vp + p.Kyy * vy - p.Dy * dps - p.coulomb_yaw * np.sign(dps)
           - 2.0 * p.m * r * dr * dth * dps)
    return np.array([pitch / pitch_inertia(p), yaw / yaw_inertia(p, th)])
