"""Fidelity figures of the MJCF against the plant's equations, for the model README.

* :func:`plant_accel`: the extended equations of motion (eqs. (4)-(5) plus the
  centre-of-mass offset h and Coulomb friction; equal to ``HeliModel.accel`` when both
  are zero);
* :func:`qacc_fidelity`: MuJoCo's qacc against :func:`plant_accel` at random states and
  inputs (velocities clear of zero, where dry friction is single-valued);
* :func:`backlash_fidelity`: the gear slack against the play operator of eq. (1).
"""

from __future__ import annotations

import mujoco
import numpy as np

from twin.plant.backlash import play
from twin.plant.model_builder import build_model
from twin.plant.params import HeliParams
from twin.plant.twin import Twin

__all__ = ["plant_accel", "qacc_fidelity", "backlash_fidelity", "FRICTION_CLEAR_RAD_S"]

#: Smallest |velocity| at which :func:`qacc_fidelity` samples, rad/s. Below about
#: |qacc| dt MuJoCo's regularised dry friction may hold the joint (stick) instead of
#: opposing the velocity with its full value, and the friction force is set-valued.
FRICTION_CLEAR_RAD_S = 0.2


def plant_accel(p: HeliParams, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """[theta_ddot, psi_ddot] of the extended plant (rad/s^2), for ``x2`` clear of zero.

    The point mass m sits at (L, 0, -h) in the pitch frame, so its horizontal radius is
    r = L cos(theta) + h sin(theta) and r' = dr/dtheta = h cos(theta) - L sin(theta)::

        (Jp + m (L^2 + h^2)) theta'' = Kpp Vp + Kpy Vy - m g (L cos + h sin) - Dp theta'
                                       - Cp sgn(theta') + m r r' psi'^2
        (Jy + m r^2) psi'' = Kyp Vp + Kyy Vy - Dy psi' - Cy sgn(psi') - 2 m r r' theta' psi'

    With h = Cp = Cy = 0 these are eqs. (4)-(5).
    """
    th = float(x1[0])   # the yaw angle does not enter
    dth, dps = float(x2[0]), float(x2[1])
    vp, vy = float(tau[0]), float(tau[1])
    c, s = np.cos(th), np.sin(th)
    r = p.L * c + p.h * s
    dr = p.h * c - p.L * s
    pitch = (p.Kpp * vp + p.Kpy * vy - p.m * p.g * (p.L * c + p.h * s) - p.Dp * dth
             - p.coulomb_pitch * np.sign(dth) + p.m * r * dr * dps**2)
    yaw = (p.Kyp * vp + p.Kyy * vy - p.Dy * dps - p.coulomb_yaw * np.sign(dps)
           - 2.0 * p.m * r * dr * dth * dps)
    return np.array([pitch / (p.Jp + p.m * (p.L**2 + p.h**2)), yaw / (p.Jy + p.m * r**2)])


def qacc_fidelity(params: HeliParams, rng: np.random.Generator, n: int = 1000,
                  *, backlash: bool = False) -> np.ndarray:
    """Max relative qacc error [pitch, yaw] over ``n`` random states and inputs.

    Relative error is ``|qacc - ref| / max(|ref|, 1e-3 rad/s^2)``.
    """
    m = build_model(params, backlash=backlash)
    d = mujoco.MjData(m)
    qadr = [m.joint("pitch").qposadr[0], m.joint("yaw").qposadr[0]]
    vadr = [m.joint("pitch").dofadr[0], m.joint("yaw").dofadr[0]]
    motors = [m.actuator("pitch_motor").id, m.actuator("yaw_motor").id]
    vlim = np.minimum(params.voltage_limits, 100.0)
    worst = np.zeros(2)
    for _ in range(n):
        x1 = np.array([rng.uniform(params.pitch_min, params.pitch_max) * 0.95,
                       rng.uniform(-np.pi, np.pi)])
        x2 = rng.uniform(FRICTION_CLEAR_RAD_S, 3.0, 2) * rng.choice([-1.0, 1.0], 2)
        tau = rng.uniform(-vlim, vlim)
        mujoco.mj_resetData(m, d)
        d.qpos[qadr], d.qvel[vadr], d.ctrl[motors] = x1, x2, tau
        mujoco.mj_forward(m, d)
        ref = plant_accel(params, x1, x2, tau)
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
