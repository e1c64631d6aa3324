"""The rig's sensor model: what its encoders report, for one rig or many.

A rig with optical encoders reports each angle rounded to its channel's resolution (a whole
number of counts), and its rate as the finite difference of successive readings through a
first-order low-pass ``w s / (s + w)`` (gain per sample
:func:`~twin.plant.equations.rate_filter_gain`; 1 where the preset gives no cutoff). A
channel whose resolution is 0 has no encoder: it reports the true angle and rate.

The functions are plain arithmetic, so the same code runs on one channel's Python floats (a
single :class:`~twin.plant.twin.Twin`, per channel: numpy's per-call cost on two numbers
would double its step) and on arrays (a :class:`~twin.plant.batch.BatchTwin`'s ``(N, 2)``
columns), and gives the same floats on both.

==============  ====================================================  ==========
name            meaning                                               unit
==============  ====================================================  ==========
``angle``       true angle now (theta or psi)                         rad
``rate``        true rate now                                         rad/s
``last_angle``  the last reported angle                               rad
``last_rate``   the last reported rate                                rad/s
``resolution``  the channel's encoder step; 0 = no encoder (exact)    rad
``gain``        rate filter gain per sample                           --
``period``      sample period                                         s
==============  ====================================================  ==========
"""

from __future__ import annotations

import numpy as np

__all__ = ["quantise", "filtered_rate", "first_report", "next_report"]

#: one channel's Python float, or an array of channels
Value = float | np.ndarray

#: Adding and subtracting 1.5 * 2**52 rounds a double to a whole number, ties to even, with
#: two additions that work alike on floats and arrays (as ``round`` and ``np.rint`` do, for
#: any count below 2**51: an angle of 1e12 rad at the finest encoder).
_ROUNDER = 1.5 * 2.0 ** 52


def _pick(encoded: bool | np.ndarray, reading: Value, exact: Value) -> Value:
    """``reading`` where the channel has an encoder, else ``exact`` (elementwise on arrays)."""
    if encoded is True:        # one channel (a float compared: the bool singletons)
        return reading
    if encoded is False:
        return exact
    return np.where(encoded, reading, exact)


def quantise(angle: Value, resolution: Value) -> Value:
    """The encoder reading of ``angle``: the nearest multiple of ``resolution`` (> 0), ties
    to even."""
    return ((angle / resolution + _ROUNDER) - _ROUNDER) * resolution


def filtered_rate(last_rate: Value, reading: Value, last_reading: Value, gain: Value,
                  period: float) -> Value:
    """The rate estimate ``r + gain ((q - q_last) / period - r)``: the finite difference of
    the readings ``q_last`` -> ``q``, low-pass filtered from the last rate ``r`` (the twin's
    encoders here, and the real rig's in :mod:`twin.hal.quanser`)."""
    return last_rate + gain * ((reading - last_reading) / period - last_rate)


def first_report(angle: Value, rate: Value, resolution: Value) -> tuple[Value, Value]:
    """``(angle, rate)`` reported at a reset: the reading and a rate of 0 where there is an
    encoder (no earlier reading to differentiate), else the true values."""
    encoded = resolution > 0
    reading = quantise(angle, _pick(encoded, resolution, 1.0))
    return _pick(encoded, reading, angle), _pick(encoded, 0.0, rate)


def next_report(angle: Value, rate: Value, last_angle: Value, last_rate: Value,
                resolution: Value, gain: Value, period: float) -> tuple[Value, Value]:
    """``(angle, rate)`` reported one sample after ``(last_angle, last_rate)``: the reading,
    and the :func:`filtered_rate` of the readings where the channel has an encoder."""
    encoded = resolution > 0
    reading = quantise(angle, _pick(encoded, resolution, 1.0))
    filtered = filtered_rate(last_rate, reading, last_angle, gain, period)
    return _pick(encoded, reading, angle), _pick(encoded, filtered, rate)
