"""The MJCF gear slack reproduces the play operator of eq. (1)."""

from __future__ import annotations

import numpy as np
import pytest
from _support import gear_positions

from twin import Twin
from twin.plant.backlash import PlayOperator, play


def slow_triangle(t: np.ndarray, amplitude: float, period: float) -> np.ndarray:
    """A triangle wave starting at 0 (a physical sweep starts from rest), V."""
    return amplitude * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * t / period))


def band_limited_sweep(t: np.ndarray, rng: np.random.Generator, amplitude: float,
                       f_max: float) -> np.ndarray:
    freqs = rng.uniform(0.05, f_max, 8)
    phases = rng.uniform(0, 2 * np.pi, 8)
    x = (np.sin(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None])
         - np.sin(phases[:, None])).sum(0)  # starts from 0 V
    return amplitude * x / np.abs(x).max()


def test_play_operator_closed_form():
    op = PlayOperator(0.8, 0.2, -0.25)
    assert op(1.0) == pytest.approx(0.8 * (1.0 - 0.2))   # rising: upper line
    assert op(0.9) == pytest.approx(0.64)                 # inside the band: holds
    assert op(-1.0) == pytest.approx(0.8 * (-1.0 + 0.25))  # falling: lower line
    with pytest.raises(ValueError):
        PlayOperator(0.8, -0.2, -0.25)


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_slow_triangle_matches_reference(params):
    tw = Twin(params)
    p = tw.params
    t = np.arange(0, 16.0, tw.control_period)
    amp = min(10.0, 0.9 * float(np.min(p.voltage_limits)) if np.isfinite(
        p.voltage_limits).all() else 10.0)
    u = np.stack([slow_triangle(t, amp, 8.0), slow_triangle(t, 0.7 * amp, 4.0)], axis=1)
    got = gear_positions(tw, u)
    ref = play(u, p.kappa, p.B1, p.B2)
    span = np.ptp(ref, axis=0)
    err = np.abs(got - ref).max(axis=0) / span
    assert np.all(err <= 0.01), f"max |tau_mjcf - tau_ref| / span = {err}"

    # slope of the loop on a rising stretch, and its width between the two lines
    rising = (np.gradient(u[:, 0]) > 0) & (np.abs(got[:, 0] - p.kappa * (u[:, 0] - p.B1)) < 0.05)
    slope = np.polyfit(u[rising, 0], got[rising, 0], 1)[0]
    assert slope == pytest.approx(p.kappa, rel=0.01)
    level = 0.3 * amp * p.kappa
    up = u[np.argmin(np.abs(np.where(np.gradient(u[:, 0]) > 0, got[:, 0], np.inf) - level)), 0]
    down = u[np.argmin(np.abs(np.where(np.gradient(u[:, 0]) < 0, got[:, 0], np.inf) - level)), 0]
    assert up - down == pytest.approx(p.B1 - p.B2, abs=0.02)


def test_random_sweep_matches_reference(rng):
    tw = Twin("paper")
    p = tw.params
    t = np.arange(0, 20.0, tw.control_period)
    u = np.stack([band_limited_sweep(t, rng, 60.0, 0.5), band_limited_sweep(t, rng, 120.0, 0.3)],
                 axis=1)
    got = gear_positions(tw, u)
    ref = play(u, p.kappa, p.B1, p.B2)
    err = np.abs(got - ref).max(axis=0) / np.ptp(ref, axis=0)
    assert np.all(err <= 0.01), f"max |tau_mjcf - tau_ref| / span = {err}"


def test_large_jumps_settle_without_warnings():
    """Single-step jumps of hundreds of volts stay stable and settle onto eq. (1)."""
    tw = Twin("paper")
    p = tw.params
    u = np.zeros((400, 2))
    u[50:200] = [300.0, -250.0]
    u[200:] = [-120.0, 80.0]
    got = gear_positions(tw, u)
    ref = play(u, p.kappa, p.B1, p.B2)
    for k in (190, 399):  # settled before each jump ends
        np.testing.assert_allclose(got[k], ref[k], atol=0.01 * 300)


def test_backlash_off_applies_command_directly():
    tw = Twin("paper", backlash=False)
    tw.step([1.5, -2.0])
    np.testing.assert_array_equal(tw.tau, [1.5, -2.0])
    np.testing.assert_array_equal(tw.data.ctrl[:2], [1.5, -2.0])
    assert tw.gear_position is None and tw.model.nu == 2


@pytest.mark.parametrize("params", ["paper", "quanser-heli"])
def test_each_line_has_its_own_offset(params):
    """On the rising line tau = kappa (u - B1), on the falling line kappa (u - B2).

    A clearance mirrored between the sides (B1 and B2 swapped) keeps the slope and the
    loop width B1 - B2 that the tests above check, and shifts both lines by
    kappa |B1 + B2| (0.04 V for the paper's values): the offsets are held to a tenth of it.
    """
    tw = Twin(params)
    p = tw.params
    assert abs(p.B1 + p.B2) > 0.01                       # the presets are asymmetric
    t = np.arange(0, 8.0, tw.control_period)
    u = slow_triangle(t, 5.0, 8.0)                       # 0 -> 5 -> -5 -> 0 V
    got = gear_positions(tw, np.stack([u, -u], axis=1))
    du = np.gradient(u)
    # settled on a line: well past the turn-arounds at t = 2 s and 6 s
    rising = (du > 0) & (t > 6.5)
    falling = (du < 0) & (t > 2.5) & (t < 5.5)
    tol = 0.1 * p.kappa * abs(p.B1 + p.B2)
    for ch, sign in ((0, 1.0), (1, -1.0)):
        offset = got[:, ch] - p.kappa * sign * u
        up, down = (rising, falling) if sign > 0 else (falling, rising)
        np.testing.assert_allclose(offset[up], -p.kappa * p.B1, atol=tol)
        np.testing.assert_allclose(offset[down], -p.kappa * p.B2, atol=tol)
