"""Take-off from rest: a transition reference from the pose the rig reports to the scenario.

A real 2-DOF helicopter rests on its pitch stop (−40.5° on the Quanser rig), far outside any
tracking bound k_a of a reference that starts level. Started there, a barrier law breaches at
t = 0 and a linear law answers a 0.7 rad step. :class:`TakeOffPlanner` instead joins a
transition in front of the scenario:

- from the first sample's measured pose and rate ``(y0, v0)``, with zero acceleration (a
  rate beyond half the bound is held to it, as when the free-running twin is still falling
  onto its stop; if even that cannot keep the bound, from rest);
- to the scenario's reference at its own start ``(y_d(0), ẏ_d(0), ÿ_d(0))``;
- along a quintic per axis (continuous position, rate and acceleration at both ends), over
  ``T = max(min_s, 15/8 · d / max_rate, sqrt(10/√3 · d / max_accel))`` seconds, with
  ``d = max|y_d(0) − y0|`` (15/8 and 10/√3 are the peak rate and acceleration of a
  rest-to-rest quintic over d/T and d/T²), lengthened by 10 % steps until the quintic's
  peak rate and acceleration on either axis are at most ``max_rate`` (0.5 rad/s) and
  ``max_accel`` (0.35 rad/s², the paper reference's own peak).

Why the acceleration bound: with the rate bound alone a 0.41 rad yaw gap took 1.5 s at
1 rad/s² peak. On the physical AERO (rotor lag 0.17 s, ±24 V) PID then fell behind by
0.96 k_a on ``sim:`` and breached in real time, where the link adds its delay; at
0.35 rad/s² it stays within 0.68 k_a (the 2-DOF Helicopter's PID: 0.73 → 0.43 k_a). Measured
from rest with yaw 0, +0.41 and −0.6 rad: ``tests/test_takeoff.py``.

The scenario then runs whole, delayed by T: the followed reference is
``y(t) = quintic(t)`` for ``t < T`` and ``y_d(t − T)`` after. The controller (its barrier
included) and every summary figure see this followed reference; the summary reports the
transition's figures apart (``takeoff``). When the pose is already within
:data:`POSE_TOLERANCE_RAD` of the scenario's start (``sim:`` and a lockstep rig start at
x(0) = 0, as the paper does), there is no transition and the run is the scenario alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.base import Reference

__all__ = ["TakeOff", "TakeOffPlanner", "TakeOffError", "quintic_coefficients",
           "quintic_values", "START_FROM", "TAKEOFF_RATE_RAD_S", "TAKEOFF_ACCEL_RAD_S2",
           "TAKEOFF_MIN_S", "TAKEOFF_MAX_S", "POSE_TOLERANCE_RAD"]

#: ``--start-from`` choices: the pose the rig reports (a transition first) or the scenario
#: at once, whatever the pose.
START_FROM = ("rest", "zero")
#: Peak rate of the transition on either axis, rad/s (about 29 deg/s).
TAKEOFF_RATE_RAD_S = 0.5
#: Peak acceleration of the transition on either axis, rad/s^2: the paper's reference itself
#: peaks at 0.35 rad/s^2 (yaw). A faster take-off asks the rotors for more torque than the
#: AERO's saturated, lagging motors give, and its laws fall behind the reference (PID by
#: 0.96 k_a at 1 rad/s^2, see the module docstring).
TAKEOFF_ACCEL_RAD_S2 = 0.35
#: Peak acceleration of a rest-to-rest quintic over a gap d in T s: 10 / sqrt(3) d / T^2.
_REST_TO_REST_ACCEL = 10.0 / math.sqrt(3.0)
#: Shortest transition, s.
TAKEOFF_MIN_S = 1.0
#: Longest transition, s (the run log is sized for it; a pose farther away is refused).
TAKEOFF_MAX_S = 20.0
#: A pose this close to the scenario's start (rad, each axis) needs no transition.
POSE_TOLERANCE_RAD = 1e-3
_RATE_GRID = 401


class TakeOffError(ValueError):
    """No transition within :data:`TAKEOFF_MAX_S` keeps the rate bound."""


def quintic_coefficients(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray,
                         v1: np.ndarray, a1: np.ndarray, T: float) -> np.ndarray:
    """Coefficients ``c[0..5]`` (6, n) of ``p(t) = sum c_i t^i`` meeting position, rate and
    acceleration ``(p0, v0, a0)`` at t = 0 and ``(p1, v1, a1)`` at t = T, per column."""
    d = np.asarray(p1, float) - np.asarray(p0, float)
    v0, v1, a0, a1 = (np.asarray(x, float) for x in (v0, v1, a0, a1))
    c3 = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * d - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5)
    return np.array([np.asarray(p0, float), v0, a0 / 2, c3, c4, c5])


def quintic_values(c: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, rate, acceleration of the quintic ``c`` (6, 2) at times ``t`` (N, 1); of N
    quintics ``c`` (6, N, 2), each at its own time ``t`` (N, 1), alike."""
    p = ((((c[5] * t + c[4]) * t + c[3]) * t + c[2]) * t + c[1]) * t + c[0]
    v = (((5 * c[5] * t + 4 * c[4]) * t + 3 * c[3]) * t + 2 * c[2]) * t + c[1]
    a = ((20 * c[5] * t + 12 * c[4]) * t + 6 * c[3]) * t + 2 * c[2]
    return p, v, a


class TakeOff:
    """The followed reference: a quintic transition of ``duration`` s, then ``scenario``
    delayed by it (see the module docstring). Called like any reference generator."""

    name = "takeoff"

    def __init__(self, scenario: Any, start: np.ndarray, start_rate: np.ndarray,
                 duration: float, max_rate: float, max_accel: float = math.inf) -> None:
        self.scenario = scenario
        self.start = np.asarray(start, dtype=float).copy()
        self.start_rate = np.asarray(start_rate, dtype=float).copy()
        self.duration = float(duration)
        self.max_rate = float(max_rate)
        self.max_accel = float(max_accel)
        end = scenario(0.0)
        self.coefficients = (quintic_coefficients(self.start, self.start_rate, np.zeros(2),
                                                  end.y_d, end.yd_dot, end.yd_ddot,
                                                  self.duration)
                             if self.duration > 0 else np.zeros((6, 2)))

    def __call__(self, t: float) -> Reference:
        """The followed reference at run time ``t``, s."""
        T = self.duration
        if t >= T:
            return self.scenario(t - T)
        p, v, a = quintic_values(self.coefficients, np.array([[float(t)]]))
        return Reference(p[0], v[0], a[0])

    def peak_rate(self) -> float:
        """The transition's largest |rate| on either axis, rad/s (on a fine grid)."""
        return self._peak(1)

    def peak_accel(self) -> float:
        """The transition's largest |acceleration| on either axis, rad/s^2 (on a fine
        grid)."""
        return self._peak(2)

    def _peak(self, order: int) -> float:
        if self.duration <= 0:
            return 0.0
        t = np.linspace(0.0, self.duration, _RATE_GRID)[:, None]
        return float(np.max(np.abs(quintic_values(self.coefficients, t)[order])))

    def steps(self, period: float) -> int:
        """Control steps of the transition at ``period`` s."""
        return int(math.ceil(self.duration / period - 1e-9)) if self.duration > 0 else 0

    def describe(self) -> dict[str, Any]:
        """The transition and the scenario it leads to (JSON-ready)."""
        inner = self.scenario.describe()
        return {"name": self.name, "from_pose_rad": self.start.tolist(),
                "from_rate_rad_s": self.start_rate.tolist(), "duration_s": self.duration,
                "max_rate_rad_s": self.max_rate, "peak_rate_rad_s": self.peak_rate(),
                "max_accel_rad_s2": self.max_accel, "peak_accel_rad_s2": self.peak_accel(),
                "scenario": inner}


class TakeOffPlanner:
    """Plans the :class:`TakeOff` of a run from its first sample (``--start-from rest``).

    Parameters
    ----------
    max_rate
        Peak rate of the transition on either axis, rad/s.
    max_accel
        Peak acceleration of the transition on either axis, rad/s^2.
    min_s, max_s
        Shortest and longest transition, s.
    tolerance
        A pose within this of the scenario's start (rad, both axes) gets no transition.
    """

    def __init__(self, *, max_rate: float = TAKEOFF_RATE_RAD_S,
                 max_accel: float = TAKEOFF_ACCEL_RAD_S2, min_s: float = TAKEOFF_MIN_S,
                 max_s: float = TAKEOFF_MAX_S, tolerance: float = POSE_TOLERANCE_RAD) -> None:
        if not (max_rate > 0 and max_accel > 0 and 0 < min_s <= max_s):
            raise ValueError("take-off: need max_rate > 0, max_accel > 0 and "
                             "0 < min_s <= max_s")
        self.max_rate, self.min_s, self.max_s = float(max_rate), float(min_s), float(max_s)
        self.max_accel = float(max_accel)
        self.tolerance = float(tolerance)

    def max_steps(self, period: float) -> int:
        """The most control steps a transition may take (to size the run log)."""
        return int(math.ceil(self.max_s / period)) + 1

    def plan(self, scenario: Any, state: np.ndarray) -> TakeOff:
        """The followed reference from the measured ``state`` [θ, ψ, θ̇, ψ̇] to ``scenario``.

        Raises
        ------
        TakeOffError
            No transition within ``max_s`` keeps the rate bound (a pose too far, or a
            scenario that starts faster than ``max_rate``).
        """
        s = np.asarray(state, dtype=float)
        pose, rate = s[:2], s[2:4]
        if not np.all(np.isfinite(s)):
            raise TakeOffError(f"take-off: the rig's first state is not finite: {s.tolist()}")
        start = scenario(0.0)
        gap = float(np.max(np.abs(start.y_d - pose)))
        if gap <= self.tolerance:
            return TakeOff(scenario, pose, rate, 0.0, self.max_rate, self.max_accel)
        # a rig still moving (the free-running twin falling onto its stop) starts the
        # transition at its rate, held to half the bound (else no quintic keeps the bound)
        for start_rate in (np.clip(rate, -0.5 * self.max_rate, 0.5 * self.max_rate),
                           np.zeros(2)):
            plan = self._fit(scenario, pose, start_rate, gap)
            if plan is not None:
                return plan
        raise TakeOffError(
            f"take-off: no transition of at most {self.max_s:g} s from the pose "
            f"{np.round(pose, 4).tolist()} rad to the scenario's start "
            f"{np.round(start.y_d, 4).tolist()} rad keeps the rate within "
            f"{self.max_rate:g} rad/s (move the rig nearer, or --start-from zero)")

    def _fit(self, scenario: Any, pose: np.ndarray, rate: np.ndarray, gap: float
             ) -> TakeOff | None:
        """The shortest transition (10 % steps from the rest-to-rest estimate) that keeps
        the rate and acceleration bounds, or None if none of at most ``max_s`` does."""
        T = max(self.min_s, 15.0 / 8.0 * gap / self.max_rate,
                math.sqrt(_REST_TO_REST_ACCEL * gap / self.max_accel))
        while True:
            plan = TakeOff(scenario, pose, rate, T, self.max_rate, self.max_accel)
            if (plan.peak_rate() <= self.max_rate * (1 + 1e-9)
                    and plan.peak_accel() <= self.max_accel * (1 + 1e-9)):
                return plan
            if T >= self.max_s:
                return None
            T = min(self.max_s, 1.1 * T)
