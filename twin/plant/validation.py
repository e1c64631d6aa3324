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
from twin.plant.equations import ideal_accel
from twin.plant.glue import set_air_ctrl
from twin.plant.model_builder import ModelIndex, build_model
from twin.plant.params import HeliParams
from twin.plant.twin import Twin

__all__ = ["plant_accel", "qacc_fidelity", "backlash_fidelity", "FRICTION_CLEAR_RAD_S",
           "physical_accel", "physical_qacc_fidelity"]

#: Smallest |velocity| at which :func:`qacc_fidelity` samples, rad/s. Below about
#: |qacc| dt MuJoCo's regularised dry friction may hold the joint (stick) instead of
#: opposing the velocity with its full value, and the friction force is set-valued.
FRICTION_CLEAR_RAD_S = 0.2


def plant_accel(p: HeliParams, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """[theta_ddot, psi_ddot] of the ideal structure's extended plant (rad/s^2): the
    equations of :func:`twin.plant.equations.ideal_accel`, their one home."""
    return ideal_accel(p, x1, x2, tau)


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


# ---------------------------------------------------------------------------------------
# The physical structure: an independent Lagrangian of the beam and two spinning rotors.

def _rot_x(a: complex) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=complex)


def _rot_y(a: complex) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=complex)


def _rot_z(a: complex) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=complex)


def _physical_bodies(p: HeliParams, theta: complex) -> list[tuple]:
    """Each moving body as (mass, COM position, rotation, body inertia, Jv, Jw) at yaw 0.

    Generalised coordinates q = [psi, theta, phi_main, phi_tail] (yaw, pitch, the two
    rotor spin angles). Jacobians are 3 x 4, written from the kinematics: the yaw axis is
    world z, the pitch axis is the yaw frame's -y through the same point, the main rotor
    spins about the beam's z and the tail rotor about the beam's y.
    """
    from twin.plant.params import ROTOR_MASS

    ez = np.array([0, 0, 1], dtype=complex)
    ey = np.array([0, 1, 0], dtype=complex)
    axis_yaw, axis_pitch = ez, -ey            # world frame at psi = 0
    r_beam = _rot_y(-theta)                  # beam frame: nose-up positive theta
    zero = np.zeros(3, dtype=complex)

    def jv(point: np.ndarray) -> np.ndarray:
        return np.stack([np.cross(axis_yaw, point), np.cross(axis_pitch, point), zero, zero], 1)

    bodies = []
    com = r_beam @ np.array([p.L, 0.0, -p.h])
    jw = np.stack([axis_yaw, axis_pitch, zero, zero], 1)
    tilt = _rot_y(-p.beam_tilt)              # principal axes: beam_tilt nose-up from the beam's
    inertia = tilt @ np.diag([p.beam_ixx, p.beam_iyy, p.beam_izz]).astype(complex) @ tilt.T
    bodies.append((p.m, com, r_beam, inertia, jv(com), jw))
    for k, (arm, frame, inertia) in enumerate((
            (p.rotor_arm_pitch, np.eye(3), p.rotor_inertia_pitch),
            (-p.rotor_arm_yaw, _rot_x(-np.pi / 2), p.rotor_inertia_yaw))):
        r_rotor = r_beam @ frame
        hub = r_beam @ np.array([arm, 0.0, 0.0])
        spin_axis = r_rotor @ ez
        jw_r = jw.copy()
        jw_r[:, 2 + k] = spin_axis
        bodies.append((ROTOR_MASS, hub, r_rotor, np.diag([0.5 * inertia, 0.5 * inertia, inertia]),
                       jv(hub), jw_r))
    return bodies


def _physical_mass_matrix(p: HeliParams, theta: complex) -> np.ndarray:
    """M(theta) of the Lagrangian, 4 x 4 (complex-safe, for complex-step derivatives)."""
    m_q = np.zeros((4, 4), dtype=complex)
    for mass, _, rot, inertia, jv, jw in _physical_bodies(p, theta):
        m_q += mass * jv.T @ jv + jw.T @ (rot @ inertia @ rot.T) @ jw
    m_q[0, 0] += p.Jy      # armatures: extra inertia about each axis
    m_q[1, 1] += p.Jp
    return m_q


def physical_accel(p: HeliParams, theta: float, qvel: np.ndarray, volts: np.ndarray
                   ) -> np.ndarray:
    """qacc [psi'', theta'', phi_main'', phi_tail''] of the physical rig, from its Lagrangian.

    ``L = 1/2 q'^T M(theta) q' - V(theta)``: M depends on the pitch alone (yaw is a symmetry,
    the rotors are axisymmetric), so the Coriolis and centrifugal terms are
    ``c = M_theta q' theta' - 1/2 (q'^T M_theta q') e_theta``, with ``M_theta = dM/dtheta``
    taken by a complex step (exact to rounding). The generalised forces are gravity,
    viscous, Coulomb and quadratic air drag (``-c q'|q'|``, ``beam_drag_*``) on yaw and
    pitch, the one-sided pitch spring ``-k max(theta - from, 0)`` (``pitch_spring*``), the
    motors ``G (V - Ke phi')`` on the spin coordinates, and the thrust ``kT phi'|phi'|``
    (``kT`` times ``thrust_reverse_*`` for phi' < 0) and drag torque ``-kQ phi'|phi'|``
    of each rotor mapped through its hub's Jacobians. ``qvel`` = [psi', theta', phi_main',
    phi_tail'] with yaw and pitch rates clear of zero (single-valued dry friction).
    """
    h = 1e-20
    m_q = _physical_mass_matrix(p, theta).real
    m_theta = _physical_mass_matrix(p, theta + 1j * h).imag / h
    qd = np.asarray(qvel, dtype=float)
    coriolis = m_theta @ qd * qd[1]
    coriolis[1] -= 0.5 * qd @ m_theta @ qd
    q_force = np.zeros(4)
    bodies = _physical_bodies(p, theta + 1j * h)
    for mass, com, *_ in bodies:                     # gravity: -dV/dtheta, V = sum m g z
        q_force[1] -= mass * p.g * com[2].imag / h
    bodies = _physical_bodies(p, theta)
    q_force[0] -= (p.Dy * qd[0] + p.coulomb_yaw * np.sign(qd[0])
                   + p.beam_drag_yaw * qd[0] * abs(qd[0]))
    q_force[1] -= (p.Dp * qd[1] + p.coulomb_pitch * np.sign(qd[1])
                   + p.beam_drag_pitch * qd[1] * abs(qd[1]))
    q_force[1] -= p.pitch_spring * max(theta - p.pitch_spring_from, 0.0)
    for k, ch in enumerate(("pitch", "yaw")):
        w = qd[2 + k]
        q_force[2 + k] += getattr(p, f"motor_gain_{ch}") * (
            volts[k] - getattr(p, f"motor_emf_{ch}") * w)
        _, _, rot, _, jv, jw = bodies[1 + k]
        axis = (rot @ np.array([0.0, 0.0, 1.0])).real
        sign = 1.0 if ch == "pitch" else -1.0      # main thrust along +z, tail along -z
        k_t = getattr(p, f"thrust_{ch}") * (getattr(p, f"thrust_reverse_{ch}") if w < 0 else 1.0)
        thrust = sign * k_t * w * abs(w) * axis
        drag = -getattr(p, f"drag_{ch}") * w * abs(w) * axis
        q_force += jv.real.T @ thrust + jw.real.T @ drag
    return np.linalg.solve(m_q, q_force - coriolis)


def physical_qacc_fidelity(params: HeliParams, rng: np.random.Generator, n: int = 300
                           ) -> float:
    """Max relative qacc error of the physical MJCF against :func:`physical_accel`.

    Random pitch within the stops, yaw and pitch rates clear of zero, rotor speeds and
    voltages over the rig's range; the relative error of each coordinate is
    ``|qacc - ref| / max(|ref|, 1e-3)``.
    """
    if not params.physical:
        raise ValueError(f"{params.name!r} is not the physical structure")
    m = build_model(params, backlash=False)
    d = mujoco.MjData(m)
    names = ("yaw", "pitch", "main_rotor_spin", "tail_rotor_spin")
    qadr = [int(m.joint(j).qposadr[0]) for j in names]
    vadr = [int(m.joint(j).dofadr[0]) for j in names]
    motors = [m.actuator("pitch_motor").id, m.actuator("yaw_motor").id]
    idx = ModelIndex.of(m)
    vlim = np.minimum(params.voltage_limits, 100.0)
    worst = 0.0
    for _ in range(n):
        theta = rng.uniform(params.pitch_min, params.pitch_max) * 0.95
        qvel = np.concatenate([rng.uniform(FRICTION_CLEAR_RAD_S, 3.0, 2) * rng.choice([-1, 1], 2),
                               rng.uniform(-400.0, 400.0, 2)])
        volts = rng.uniform(-vlim, vlim)
        mujoco.mj_resetData(m, d)
        d.qpos[qadr] = [rng.uniform(-np.pi, np.pi), theta, *rng.uniform(-np.pi, np.pi, 2)]
        d.qvel[vadr] = qvel
        d.ctrl[motors] = volts
        set_air_ctrl(idx, d.qvel, d.ctrl)        # the twin's glue, as before each step
        mujoco.mj_forward(m, d)
        ref = physical_accel(params, theta, qvel, volts)
        err = np.abs(d.qacc[vadr] - ref) / np.maximum(np.abs(ref), 1e-3)
        worst = max(worst, float(err.max()))
    return worst
