"""Fidelity figures of the MJCF against the paper's equations, for the model README.

* :func:`qacc_fidelity`: MuJoCo's qacc against eqs. (4)-(5) (``HeliModel.accel``) at
  random states and inputs;
* :func:`backlash_fidelity`: the gear slack against the play operator of eq. (1).
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.plant.backlash import play
from twin.plant.model_builder import build_model
from twin.plant.params import HeliParams
from twin.plant.twin import Twin

__all__ = ["qacc_fidelity", "backlash_fidelity"]


def qacc_fidelity(params: HeliParams, rng: np.random.Generator, n: int = 1000,
                  *, backlash: bool = False) -> np.ndarray:
    """Max relative qacc error [pitch, yaw] over ``n`` random states and inputs.

    Relative error is ``|qacc - ref| / max(|ref|, 1e-3 rad/s^2)``.
    """
    m = build_model(params, backlash=backlash)
    d = mujoco.MjData(m)
    model = params.model()
    qadr = [m.joint("pitch").qposadr[0], m.joint("yaw").qposadr[0]]
    vadr = [m.joint("pitch").dofadr[0], m.joint("yaw").dofadr[0]]
    motors = [m.actuator("pitch_motor").id, m.actuator("yaw_motor").id]
    vlim = np.minimum(params.voltage_limits, 100.0)
    worst = np.zeros(2)
    for _ in range(n):
        x1 = np.array([rng.uniform(params.pitch_min, params.pitch_max) * 0.95,
                       rng.uniform(-np.pi, np.pi)])
        x2 = rng.uniform(-3.0, 3.0, 2)
        tau = rng.uniform(-vlim, vlim)
        mujoco.mj_resetData(m, d)
        d.qpos[qadr], d.qvel[vadr], d.ctrl[motors] = x1, x2, tau
        mujoco.mj_forward(m, d)
        ref = model.accel(x1, x2, tau)
        worst = np.maximum(worst, np.abs(d.qacc[vadr] - ref) / np.maximum(np.abs(ref), 1e-3))
    return worst


def backlash_fidelity(params: HeliParams, u_d: np.ndarray) -> np.ndarray:
    """Max ``|tau_mjcf - tau_ref|`` as a fraction of the tau span, [pitch, yaw].

    Parameters
    ----------
    u_d
        (T, 2) desired voltages, V, applied one per control period from rest.
    """
    tw = Twin(params)
    got = np.empty_like(u_d)
    for k, uk in enumerate(u_d):
        tw.step(uk)
        got[k] = tw.gear_position
    ref = play(u_d, params.kappa, params.B1, params.B2)
    return np.abs(got - ref).max(axis=0) / np.ptp(ref, axis=0)
