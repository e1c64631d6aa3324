"""LQR+I (Riccati residual, stability, cost = 1/2 x0^T P x0) and PID (anti-windup)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from controllers.base import Reference
from controllers.lqr import LQRController, lqr_gains
from controllers.pid import PIDController, pole_placement_gains
from twin.plant.params import PRESETS

Q = np.diag([200.0, 150.0, 100.0, 200.0, 50.0, 50.0])
R = np.eye(2)


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
@pytest.mark.parametrize("theta0", [0.0, 0.3])
def test_are_residual_and_stability(preset: str, theta0: float) -> None:
    model = PRESETS[preset].model()
    k, p, a, b = lqr_gains(model, Q, R, theta0)
    res = a.T @ p + p @ a - p @ b @ np.linalg.solve(R, b.T) @ p + Q
    assert np.abs(res).max() < 1e-8 * np.abs(p).max()
    np.testing.assert_allclose(k, np.linalg.solve(R, b.T @ p), rtol=1e-12)
    assert np.linalg.eigvals(a - b @ k).real.max() < 0
    np.testing.assert_allclose(b[2:4], model.M(np.array([theta0, 0.0])), rtol=1e-15)


@pytest.mark.parametrize("preset", ["paper", "quanser-heli"])
def test_closed_loop_cost_equals_half_x0_P_x0(preset: str) -> None:
    """Cost convention: J = 1/2 int_0^inf (x^T Q x + u^T R u) dt = 1/2 x0^T P x0."""
    k, p, a, b = lqr_gains(PRESETS[preset].model(), Q, R)
    acl = a - b @ k
    x0 = np.array([0.1, -0.2, 0.05, 0.1, 0.01, -0.02])

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        x = y[:6]
        u = -k @ x
        return np.concatenate([acl @ x, [0.5 * (x @ Q @ x + u @ R @ u)]])

    horizon = 40.0 / min(abs(np.linalg.eigvals(acl).real))
    sol = scipy.integrate.solve_ivp(rhs, (0.0, horizon), np.concatenate([x0, [0.0]]),
                                    method="LSODA", rtol=1e-10, atol=1e-12)
    assert sol.y[-1, -1] == pytest.approx(0.5 * x0 @ p @ x0, rel=0.01)


def test_lqr_holds_setpoint_on_nonlinear_model_and_reset() -> None:
    params = PRESETS["quanser-heli"]
    model, dt = params.model(), params.control_period
    ctl = LQRController(model, dt)
    ref = Reference.constant([0.2, 0.5])
    x = np.zeros(4)
    for k in range(15000):
        u = ctl.compute(k * dt, x, ref).u_d
        x[2:] += dt * model.accel(x[:2], x[2:], model.kappa * u)
        x[:2] += dt * x[2:]
    np.testing.assert_allclose(x[:2], ref.y_d, atol=2e-3)
    assert np.abs(ctl.integral).max() > 0
    ctl.reset()
    assert not ctl.integral.any()
    with pytest.raises(TypeError):
        LQRController(model, dt, q=Q)


@pytest.mark.parametrize("r", [None, np.eye(2), 2.0 * np.eye(2), [1.0, 3.0],
                               [[2.0, 0.5], [0.5, 1.0]]])
def test_lqr_controller_uses_its_configured_weights(r) -> None:
    """The controller's K solves the ARE with the R it was given (Quanser's R = I by
    default), and a different R gives a different K."""
    model, dt = PRESETS["quanser-heli"].model(), 1e-3
    ctl = LQRController(model, dt) if r is None else LQRController(model, dt, R=r)
    want = R if r is None else (np.diag(r) if np.ndim(r) == 1 else np.asarray(r))
    a, b = ctl.A, ctl.B
    res = a.T @ ctl.P + ctl.P @ a - ctl.P @ b @ np.linalg.solve(want, b.T) @ ctl.P + Q
    assert np.abs(res).max() < 1e-8 * np.abs(ctl.P).max()
    np.testing.assert_allclose(ctl.K, np.linalg.solve(want, b.T @ ctl.P), rtol=1e-12)
    if not np.array_equal(want, R):
        assert not np.allclose(ctl.K, LQRController(model, dt).K, rtol=1e-3)
    q = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_allclose(LQRController(model, dt, Q=q).K,
                               lqr_gains(model, q, R)[0], rtol=1e-12)


def test_lqr_gains_follow_model_not_constants() -> None:
    k1 = lqr_gains(PRESETS["paper"].model())[0]
    k2 = lqr_gains(PRESETS["quanser-heli"].model())[0]
    assert not np.allclose(k1, k2)


def test_pid_default_gains_place_triple_pole() -> None:
    model = PRESETS["quanser-heli"].model()
    w = np.array([4.0, 6.0])
    kp, ki, kd = pole_placement_gains(model, w)
    inertia = np.array([model.a1, model.b1(0.0)])
    b = np.diag(model.K) / inertia
    d = np.array([model.Dp, model.Dy]) / inertia
    for i in range(2):
        roots = np.roots([1.0, d[i] + b[i] * kd[i], b[i] * kp[i], b[i] * ki[i]])
        np.testing.assert_allclose(roots, -w[i], atol=1e-3 * w[i])


def test_pid_integral_clamped_at_5V() -> None:
    model = PRESETS["quanser-heli"].model()
    ctl = PIDController(model, 1e-3)
    ref = Reference.constant([0.1, -0.1])
    for k in range(20000):
        out = ctl.compute(k * 1e-3, np.zeros(4), ref)
    np.testing.assert_allclose(out.diagnostics["i"], [5.0, -5.0])
    free = PIDController(model, 1e-3, anti_windup=False)
    for k in range(20000):
        out = free.compute(k * 1e-3, np.zeros(4), ref)
    assert np.abs(out.diagnostics["i"]).min() > 5.0


def test_pid_output_saturation() -> None:
    model = PRESETS["quanser-heli"].model()
    limits = PRESETS["quanser-heli"].voltage_limits
    ctl = PIDController(model, 1e-3, voltage_limits=limits)
    out = ctl.compute(0.0, np.zeros(4), Reference.constant([1.0, -1.0]))
    assert np.all(np.abs(out.u_d) <= limits) and out.diagnostics["saturated"].all()


def _recovery_time(anti_windup: bool) -> float:
    """Saturating yaw step on the nominal model; time until |e| stays below 0.02 rad."""
    params = PRESETS["quanser-heli"]
    model, dt = params.model(), params.control_period
    ctl = PIDController(model, dt, voltage_limits=params.voltage_limits, bandwidth=4.0,
                        integral_limit=1e9 if not anti_windup else 5.0,
                        anti_windup=anti_windup)
    ref = Reference.constant([0.0, 2.5])
    x = np.zeros(4)
    last_bad = 0.0
    saturated = False
    for k in range(12000):
        out = ctl.compute(k * dt, x, ref)
        saturated |= bool(out.diagnostics["saturated"].any())
        x[2:] += dt * model.accel(x[:2], x[2:], model.kappa * out.u_d)
        x[:2] += dt * x[2:]
        if np.abs(x[:2] - ref.y_d).max() > 0.02:
            last_bad = k * dt
    assert saturated
    return last_bad


def test_pid_anti_windup_recovers_faster() -> None:
    with_aw, without = _recovery_time(True), _recovery_time(False)
    assert with_aw < 10.0
    assert with_aw < 0.8 * without
