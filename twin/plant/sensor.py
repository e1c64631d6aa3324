"""The rig's sensor model: what its encoders report, for one rig or many.

A rig with optical encoders reports each angle rounded to its channel's resolution (a whole
number of counts), and its rate as the finite difference of successive readings through a
first-order low-pass ``w s / (s + w)`` (gain per sample
:func:`~twin.plant.equations.rate_filter_gain`; 1 where the preset gives no cutoff). A
channel whose resolution is 0 has no encoder: it reports the true angle and rate.

The functions work on arrays whose last axis is the channel: a single
:class:`~twin.plant.twin.Twin` passes one rig's ``(4,)`` state, a
:class:`~twin.plant.batch.BatchTwin` its ``(N, 4)`` rows, and both get the same floats.

=============  ==========================================================  =====
name           meaning                                                     unit
=============  ==========================================================  =====
``x``          true state [theta, psi, theta_dot, psi_dot]                 rad, rad/s
``measured``   the last report [theta, psi, theta_dot, psi_dot]            rad, rad/s
``resolution`` encoder step of each channel [pitch, yaw]; 0 = exact        rad
``gain``       rate filter gain per sample (scalar, or one per rig)        --
``period``     sample period                                               s
=============  ==========================================================  =====
"""

from __future__ import annotations

import numpy as np

__all__ = ["quantise", "first_report", "next_report"]


def quantise(angles: np.ndarray, resolution: np.ndarray) -> np.ndarray:
    """Encoder readings of ``angles`` [theta, psi] (rad): the nearest multiple of each
    channel's ``resolution`` (ties to even), the angle itself where the resolution is 0."""
    encoded = resolution > 0
    # + 0.0: a count of -0 reads as +0, as an encoder's integer count does
    counts = np.rint(angles / np.where(encoded, resolution, 1.0)) + 0.0
    return np.where(encoded, counts * resolution, angles)


def first_report(x: np.ndarray, resolution: np.ndarray) -> np.ndarray:
    """The report at a reset to the true state ``x``: quantised angles and a rate of 0
    where there is an encoder (no earlier reading to differentiate), else ``x`` itself."""
    angles = quantise(x[..., :2], resolution)
    rates = np.where(resolution > 0, 0.0, x[..., 2:])
    return np.concatenate((angles, rates), axis=-1)


def next_report(x: np.ndarray, measured: np.ndarray, resolution: np.ndarray,
                gain: float | np.ndarray, period: float) -> np.ndarray:
    """The report one sample after ``measured``, from the true state ``x`` now.

    The rate of an encoded channel is ``r + gain ((q - q_prev) / period - r)``: the finite
    difference of the readings ``q_prev`` -> ``q`` low-pass filtered from the last rate ``r``.
    """
    angles = quantise(x[..., :2], resolution)
    last = measured[..., 2:]
    filtered = last + gain * ((angles - measured[..., :2]) / period - last)
    rates = np.where(resolution > 0, filtered, x[..., 2:])
    return np.concatenate((angles, rates), axis=-1)
