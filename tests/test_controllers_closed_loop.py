"""Closed loop on a numpy plant: eq. (6) with the play operator of eq. (1).

This is *not* the twin: a semi-implicit Euler of ``HeliModel.accel`` at 1 ms and a numpy
play operator, good enough to hold the controllers to the acceptance figures that the twin
checks downstream (paper preset, backlash on, 25 s, paper reference, x(0) = 0):
SMC max |e| <= 0.035 rad per axis, and SMC input total variation >= 5x ANNIBOCC's per axis.
"""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest

from controllers import (
    CONTROLLER_NAMES,
    Controller,
    NonFiniteOutput,
    PaperSinusoid,
    SlidingModeController,
    make_controller,
)
from controllers.model import HeliModel
from twin.plant.params import PRESETS

PAPER = PRESETS["paper"]


def play(tau_prev: np.ndarray, u_d: np.ndarray, model: HeliModel) -> np.ndarray:
    """Eq. (1): tau follows kappa (u_d - B1) rising, kappa (u_d - B2) falling, else holds."""
    return np.clip(tau_prev, model.kappa * (u_d - model.B1), model.kappa * (u_d - model.B2))


def simulate(ctl: Controller, model: HeliModel, duration: float, dt: float
             ) -> dict[str, np.ndarray]:
    """Run ``ctl`` on the numpy plant from rest; return errors, u_d and tau histories."""
    ref_gen = PaperSinusoid()
    n = int(round(duration / dt))
    x = np.zeros(4)
    tau = np.zeros(2)
    err = np.empty((n, 2))
    u_hist = np.empty((n, 2))
    tau_hist = np.empty((n, 2))
    for k in range(n):
        t = k * dt
        ref = ref_gen(t)
        err[k] = x[:2] - ref.y_d
        u = ctl.compute(t, x, ref).u_d
        tau = play(tau, u, model)
        u_hist[k], tau_hist[k] = u, tau
        x[2:] += dt * model.accel(x[:2], x[2:], tau)
        x[:2] += dt * x[2:]
    return {"err": err, "u_d": u_hist, "tau": tau_hist}


def total_variation(sig: np.ndarray) -> np.ndarray:
    """Sum of |delta| per column, same unit as ``sig``."""
    return np.abs(np.diff(sig, axis=0)).sum(axis=0)


@cache
def _run(name: str, **kw: object) -> dict[str, np.ndarray]:
    model, dt = PAPER.model(), PAPER.control_period
    ctl = make_controller(name, model, dt, **kw)
    return simulate(ctl, model, 25.0, dt)


def test_play_operator() -> None:
    model = PAPER.model()
    tau = np.zeros(2)
    tau = play(tau, np.array([1.0, -1.0]), model)
    np.testing.assert_allclose(tau, [0.8 * 0.8, 0.8 * -0.75])
    held = play(tau, np.array([0.9, -0.9]), model)      # inside the dead band: holds
    np.testing.assert_array_equal(held, tau)


@pytest.mark.slow
@pytest.mark.parametrize("rbf_input", ["raw", "normalised"])
def test_annibocc_tracks_within_constraint(rbf_input: str) -> None:
    run = _run("annibocc", rbf_input=rbf_input)
    max_err = np.abs(run["err"]).max(axis=0)
    assert np.all(max_err < 0.01)                   # few mrad, far inside k_a = 0.1 rad
    assert np.all(np.isfinite(run["u_d"]))
    assert np.abs(run["u_d"]).max() > 50.0          # u_d of order 10^2 V (paper preset)


@pytest.mark.slow
def test_smc_acceptance_error_and_chatter() -> None:
    smc, ann = _run("smc"), _run("annibocc")
    assert np.all(np.abs(smc["err"]).max(axis=0) <= 0.035)
    ratio = total_variation(smc["tau"]) / total_variation(ann["tau"])
    assert np.all(ratio >= 5.0)


@pytest.mark.slow
def test_smc_boundary_layer_removes_chatter() -> None:
    model, dt = PAPER.model(), PAPER.control_period
    smooth = simulate(SlidingModeController(model, dt, boundary_layer=0.5), model, 5.0, dt)
    sign = simulate(SlidingModeController(model, dt), model, 5.0, dt)
    assert np.all(total_variation(smooth["tau"]) < 0.1 * total_variation(sign["tau"]))
    assert np.all(np.abs(smooth["err"]).max(axis=0) <= 0.035)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_contract_of_every_controller(name: str) -> None:
    model, dt = PAPER.model(), PAPER.control_period
    ctl = make_controller(name, model, dt)
    assert isinstance(ctl, Controller) and ctl.name == name and ctl.dt == dt
    json.dumps(ctl.describe())
    a = simulate(ctl, model, 0.5, dt)
    ctl.reset()
    b = simulate(ctl, model, 0.5, dt)
    np.testing.assert_array_equal(a["u_d"], b["u_d"])          # deterministic, reset works
    ref = PaperSinusoid()(0.0)
    with pytest.raises(NonFiniteOutput):
        ctl.compute(0.0, np.array([0.0, 0.0, np.inf, np.nan]), ref)
    with pytest.raises(TypeError):
        make_controller(name, model, dt, no_such_gain=1.0)


def test_unknown_controller_name() -> None:
    with pytest.raises(ValueError):
        make_controller("mpc", PAPER.model(), PAPER.control_period)
