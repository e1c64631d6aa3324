"""The closed-form scalar forms of the laws against their matrix (numpy) formulations.

The baselines' closed-form 2x2 algebra is checked against the matrix form of the same law
(``np.linalg.solve``, ``@``), which OpenBLAS evaluates with fused multiply-adds: the two
agree to round-off, not bit for bit. The model terms are exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import _annibocc_kernel, make_controller
from controllers.annibocc import ANNIBOCC
from controllers.base import ControlOutput, Reference
from controllers.errors import NonFiniteOutput
from controllers.model import eq7, model_terms, solve2
from twin.plant.params import PRESETS

PRESET_NAMES = ["paper", "quanser-heli"]


def _cases(seed: int, n: int = 200) -> list[tuple[np.ndarray, Reference]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.normal(scale=[0.3, 0.5, 1.0, 1.0])
        y = x[:2] + rng.normal(scale=0.03, size=2)
        out.append((x, Reference(y, rng.normal(size=2), rng.normal(size=2))))
    return out


# ---------------------------------------------------------------- reference formulations
def _smc_numpy(c, x, ref, tau_prev, offset):
    m = c.model
    x1, x2 = x[:2], x[2:]
    e, e_dot = x1 - ref.y_d, x2 - ref.yd_dot
    s = e_dot + c.gains.surface_gain * e
    switch = (np.clip(s / c.gains.boundary_layer, -1.0, 1.0) if c.gains.boundary_layer > 0
              else np.sign(s))
    accel = (ref.yd_ddot - c.gains.surface_gain * e_dot - m.F(x1, x2)
             - c.gains.switching_gain * switch)
    tau_cmd = np.linalg.solve(m.M(x1), accel)
    u_d = tau_cmd / m.kappa
    if c.gains.backlash_inverse:
        offset = np.where(tau_cmd > tau_prev, m.B1, np.where(tau_cmd < tau_prev, m.B2, offset))
        u_d = u_d + offset
    return u_d, {"e": e, "e_dot": e_dot, "s": s, "tau_cmd": tau_cmd}, tau_cmd, offset


def _lqr_numpy(c, x, ref, integral):
    m = c.model
    e = x[:2] - ref.y_d
    xi = np.concatenate([e, x[2:] - ref.yd_dot, integral])
    if c.gains.feedforward == "gravity":
        ff = np.array([m.gravity_voltage(float(ref.y_d[0])), 0.0])
    elif c.gains.feedforward == "equilibrium":
        x1 = np.array([ref.y_d[0], 0.0])
        ff = -np.linalg.solve(m.M(x1), m.F(x1, np.zeros(2)))
    elif c.gains.feedforward == "model":
        ff = np.linalg.solve(m.M(ref.y_d), ref.yd_ddot - m.F(ref.y_d, ref.yd_dot))
    else:
        ff = np.zeros(2)
    tau = ff - c.K @ xi
    integral = integral + c.dt * e
    return tau / m.kappa, {"e": e, "integral": integral, "tau": tau, "ff": ff}, integral


def _pid_numpy(c, x, ref, integral):
    e = ref.y_d - x[:2]
    p_term, d_term = c.kp * e, -c.kd * x[2:]
    tau = c.decoupling @ (p_term + integral + d_term)
    if c.gravity_feedforward:
        tau[0] += c.model.gravity_voltage(float(ref.y_d[0]))
    u_raw = tau / c.model.kappa
    u_d = np.clip(u_raw, -c.voltage_limits, c.voltage_limits)
    excess = u_raw - u_d
    step = c.ki * e * c.dt
    if c.anti_windup:
        push = (np.sign(excess)[:, None] * c.decoupling * step[None, :]) > 0
        step = np.where(push.any(axis=0), 0.0, step)
        integral = np.clip(integral + step, -c.integral_limit, c.integral_limit)
    else:
        integral = integral + step
    return u_d, {"e": e, "p": p_term, "i": integral, "d": d_term,
                 "saturated": (excess != 0).astype(float)}, integral


def _close(got: dict, want: dict) -> None:
    assert list(got) == list(want)
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-10, atol=1e-10, err_msg=key)


# ---------------------------------------------------------------- tests
@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_model_terms_are_the_model_floats_exactly(preset: str) -> None:
    m = PRESETS[preset].model()
    for x, _ in _cases(1):
        (f0, f1), mm = model_terms(m, float(x[0]), float(x[2]), float(x[3]))
        assert [f0, f1] == m.F(x[:2], x[2:]).tolist()
        assert list(mm) == m.M(x[:2]).ravel().tolist()


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_eq7_on_arrays_is_eq7_on_each_rig(preset: str) -> None:
    """One source of F and M serves a batch: rig by rig the scalar floats (to round-off)."""
    m = PRESETS[preset].model()
    x = np.array([c[0] for c in _cases(5, 64)])
    terms = [np.broadcast_to(t, len(x))   # M00, M01 do not depend on the state
             for t in eq7(m.constants, np.sin(x[:, 0]), np.cos(x[:, 0]), x[:, 2], x[:, 3])]
    for i, row in enumerate(x):
        (f0, f1), mm = model_terms(m, float(row[0]), float(row[2]), float(row[3]))
        np.testing.assert_allclose([t[i] for t in terms], [f0, f1, *mm], rtol=1e-14,
                                   atol=1e-15)


def test_solve2_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        a, b = rng.normal(size=(2, 2)), rng.normal(size=2)
        np.testing.assert_allclose(solve2(*a.ravel().tolist(), *b.tolist()),
                                   np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("gains", [{}, {"boundary_layer": 0.05}, {"backlash_inverse": True}])
def test_smc_scalar_path_matches_numpy(preset: str, gains: dict) -> None:
    plant = PRESETS[preset]
    c = make_controller("smc", plant.model(), plant.control_period, **gains)
    tau_prev, offset = np.zeros(2), np.zeros(2)
    for k, (x, ref) in enumerate(_cases(2)):
        out = c.compute(k * c.dt, x, ref)
        u_d, diag, tau_prev, offset = _smc_numpy(c, x, ref, tau_prev, offset)
        np.testing.assert_allclose(out.u_d, u_d, rtol=1e-10, atol=1e-10)
        _close(out.diagnostics, diag)


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("feedforward", ["model", "gravity", "equilibrium", "none"])
def test_lqr_scalar_path_matches_numpy(preset: str, feedforward: str) -> None:
    plant = PRESETS[preset]
    c = make_controller("lqr", plant.model(), plant.control_period, feedforward=feedforward)
    integral = np.zeros(2)
    for k, (x, ref) in enumerate(_cases(3)):
        out = c.compute(k * c.dt, x, ref)
        u_d, diag, integral = _lqr_numpy(c, x, ref, integral)
        np.testing.assert_allclose(out.u_d, u_d, rtol=1e-10, atol=1e-10)
        _close(out.diagnostics, diag)
        np.testing.assert_allclose(c.integral, integral, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("gains", [{}, {"voltage_limits": (24.0, 15.0)},
                                   {"voltage_limits": (24.0, 15.0), "anti_windup": False},
                                   {"decouple": False, "gravity_feedforward": False}])
def test_pid_scalar_path_matches_numpy(preset: str, gains: dict) -> None:
    plant = PRESETS[preset]
    c = make_controller("pid", plant.model(), plant.control_period, **gains)
    integral = np.zeros(2)
    for k, (x, ref) in enumerate(_cases(4)):
        x = x * 5.0   # large errors: saturation and the anti-windup branches
        out = c.compute(k * c.dt, x, ref)
        u_d, diag, integral = _pid_numpy(c, x, ref, integral)
        np.testing.assert_allclose(out.u_d, u_d, rtol=1e-10, atol=1e-10)
        _close(out.diagnostics, diag)
        np.testing.assert_allclose(c.integral, integral, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", ["smc", "lqr", "pid"])
def test_baselines_reject_non_finite_state(name: str) -> None:
    plant = PRESETS["paper"]
    c = make_controller(name, plant.model(), plant.control_period)
    with pytest.raises(NonFiniteOutput) as exc:
        c.compute(0.0, np.array([0.0, math.nan, 0.0, 0.0]), Reference.constant(0.0))
    assert exc.value.what == "measured_state"


@pytest.mark.skipif(not _annibocc_kernel.AVAILABLE, reason="numba not installed")
def test_annibocc_kernel_rejects_non_finite_state_and_commits_nothing() -> None:
    plant = PRESETS["paper"]
    c = ANNIBOCC(plant.model(), plant.control_period, backend="numba", rbf_input="normalised")
    ref = Reference.constant(0.0)
    c.compute(0.0, np.array([0.01, 0.02, 0.1, 0.0]), ref)
    w, u = c.weights.copy(), c.u_prev.copy()
    for bad in ([math.inf, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, math.nan]):
        with pytest.raises(NonFiniteOutput) as exc:
            c.compute(0.001, np.array(bad), ref)
        assert exc.value.what == "measured_state"
    np.testing.assert_array_equal(c.weights, w)
    np.testing.assert_array_equal(c.u_prev, u)
    # other array-likes still take the validating path
    out = c.compute(0.001, [0.01, 0.02, 0.1, 0.0], ref)
    assert np.all(np.isfinite(out.u_d))


def test_fast_dataclass_inits_keep_the_dataclass_behaviour() -> None:
    y = np.zeros(2)
    ref = Reference(y, y, y)
    assert Reference(y_d=y, yd_dot=y, yd_ddot=y).y_d is y
    with pytest.raises(AttributeError):
        ref.y_d = y  # type: ignore[misc]
    a, b = ControlOutput(y), ControlOutput(y)
    assert a.diagnostics == {} and a.diagnostics is not b.diagnostics
    assert ControlOutput(y, {"k": 1.0}).diagnostics == {"k": 1.0}
    with pytest.raises(AttributeError):
        a.u_d = y  # type: ignore[misc]
    assert "ControlOutput(u_d=" in repr(a)
