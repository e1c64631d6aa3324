"""Build a MuJoCo model of the rig from a :class:`~twin.plant.params.HeliParams` via ``MjSpec``.

``models/heli2dof.xml`` is the single source of the model's structure; its numbers
default to the ``paper`` preset. This module rewrites only the numbers, through
``mujoco.MjSpec`` (never string templating), and optionally removes the gear-slack
chains when backlash is switched off.

Gear-slack constants that follow from the timestep dt (chosen so that the slack
reproduces eq. (1) to well under 1 % of the tau span, see ``models/README.md``); at steps
shorter than :data:`GEAR_STEP_FLOOR` (1 ms) they are those of a 1 ms step:

* driver servo: ``kv = kp dt`` with a near-massless driver, so the implicit
  integrator moves the driver to ``kappa u_d`` in exactly one step (deadbeat);
* clearance wall: a joint limit with direct ``solref = (-1/dt^2, -2/dt)`` (critically
  damped, closing a penetration within about two steps);
* follower hold: damping ``5 m_gear / dt`` on the follower's absolute position.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.plant.assets import model_path, scene_path
from twin.plant.params import ROTOR_MASS, HeliParams

__all__ = ["build_spec", "build_model", "ModelIndex", "GEAR_MASS", "GEAR_SERVO_EPS",
           "GEAR_STEP_FLOOR", "GEAR_HOLD_DAMPING", "GEAR_INPUT_RAIL", "LOCKS", "LOCK_SOLIMP",
           "set_lock_angle", "ROTOR_MASS", "ROTORS"]

#: Mass and armature of each gear element (driver, follower); kg and kg (slide).
GEAR_MASS = 1e-6
#: Driver-servo softness ``eps = m_gear / (kp dt^2 / kappa^2)``: the servo closes a
#: fraction 1/(1+eps) of its error each step. Smaller is closer to deadbeat, but a jump
#: of e volts gives an explicit acceleration of about e / (eps dt^2), which MuJoCo
#: rejects above 1e10; 0.1 admits single-step jumps of several hundred volts.
GEAR_SERVO_EPS = 0.1
#: Shortest step the gear-slack constants follow, s. Below it the servo, the clearance wall
#: and the hold keep the constants of a 1 ms step (the default, where they are validated):
#: their stiffness goes as 1 / dt^2, and at 0.1 ms a jump of u_d above about 30 V in one step
#: gave an explicit acceleration above MuJoCo's 1e10 (mjWARN_BADQACC at a controller's first
#: step). With the 1 ms constants a shorter step integrates the same gear more finely: eq.
#: (1) within 1 % of the tau span and jumps of hundreds of volts settled onto it
#: (tests/test_model_builder_short_step.py).
GEAR_STEP_FLOOR = 1e-3
#: Follower hold damping in units of ``m_gear / dt``.
GEAR_HOLD_DAMPING = 5.0
#: Lower end of the one-sided pitch spring's deadband, rad: below any pitch angle.
SPRING_FREE_BELOW = 10.0
#: Input range of the gear, V, where the preset has no voltage limit: a numerical rail
#: far above the ~150 V the paper's controllers command, so that a runaway command
#: (e.g. a barrier term near its bound) is clipped instead of destabilising the gear.
GEAR_INPUT_RAIL = 1000.0

_CHANNELS = ("pitch", "yaw")

#: The rotor bodies of the physical structure, in channel order (pitch: Vp, yaw: Vy).
ROTORS = ("main_rotor", "tail_rotor")

#: Axes that an experiment may clamp (Quanser's identification procedure locks one).
LOCKS = ("yaw", "pitch")
#: Impedance of the lock: a joint equality with time constant 2 dt (the shortest MuJoCo
#: integrates stably) and impedance 0.9999; with the quanser-heli gains at full voltage the
#: locked joint creeps by about 1e-8 rad.
LOCK_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def _set_damping(obj: object, value: float) -> None:
    damping = np.array(obj.damping, dtype=float)  # MuJoCo 4 stores a 3-vector
    damping[:] = 0.0
    damping[0] = value
    obj.damping = damping


def build_spec(params: HeliParams, *, backlash: bool = True,
               lock: str | None = None, scene: bool = False) -> mujoco.MjSpec:
    """An ``MjSpec`` of the rig with ``params`` applied.

    Parameters
    ----------
    params
        Physical parameter set.
    backlash
        Keep the gear-slack chains (``True``) or remove them so that the actuators
        ``pitch_motor`` / ``yaw_motor`` take tau directly as ``ctrl``.
    lock
        ``"yaw"`` or ``"pitch"``: clamp that joint with a joint equality named
        ``<axis>_lock`` (held at 0 rad; :func:`set_lock_angle` moves it); ``None``: both free.
    scene
        Start from ``models/scene.xml`` (the rig with a floor, a sky and lights, for
        renders) instead of ``models/heli2dof.xml``; the physics is the same.
    """
    if lock is not None and lock not in LOCKS:
        raise ValueError(f"lock must be one of {', '.join(LOCKS)} or None, got {lock!r}")
    spec = mujoco.MjSpec.from_file(str(scene_path() if scene else model_path()))
    spec.option.timestep = params.timestep
    spec.option.gravity = [0.0, 0.0, -params.g]
    _set_hinges(spec, params)
    body = spec.body("pitch_body")
    body.mass = params.m
    # The centre of mass sits L along the arm and h below the pitch axis (h = 0: the
    # paper's point mass; h > 0: the pendulum of the Quanser AERO).
    body.ipos = [params.L, 0.0, -params.h]
    if lock is not None:
        eq = spec.add_equality(name=f"{lock}_lock")
        eq.type = mujoco.mjtEq.mjEQ_JOINT
        eq.name1 = lock
        eq.solref = [2.0 * params.timestep, 1.0]
        eq.solimp = list(LOCK_SOLIMP)

    # Thrust coupling: tendon coefficients are not settable in place, so rebuild them.
    coefs = {"pitch_thrust": (params.Kpp, params.Kyp), "yaw_thrust": (params.Kpy, params.Kyy)}
    for name, (c_pitch, c_yaw) in coefs.items():
        spec.delete(spec.tendon(name))
        tendon = spec.add_tendon(name=name)
        tendon.wrap_joint("pitch", c_pitch)
        tendon.wrap_joint("yaw", c_yaw)

    for ch, vmax in zip(_CHANNELS, params.voltage_limits, strict=True):
        motor = spec.actuator(f"{ch}_motor")
        if np.isfinite(vmax):
            motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            motor.ctrlrange = [-vmax, vmax]

    if backlash:
        _build_backlash(spec, params)
    else:
        for ch in _CHANNELS:
            spec.delete(spec.sensor(f"{ch}_tau"))
            spec.delete(spec.actuator(f"{ch}_gear_servo"))
            spec.delete(spec.tendon(f"{ch}_gear_output"))
            spec.delete(spec.body(f"{ch}_gear_driver"))

    if params.physical:
        _build_rotors(spec, params)

    nq = 2 + (2 if params.physical else 0) + (4 if backlash else 0)
    nu = 2 + (8 if params.physical else 0) + (2 if backlash else 0)
    for key in spec.keys:
        qpos = np.zeros(nq)
        qpos[1] = params.rest_pitch if key.name == "rest" else 0.0
        key.qpos = qpos
        key.ctrl = np.zeros(nu)
    return spec


def _set_hinges(spec: mujoco.MjSpec, params: HeliParams) -> None:
    """The yaw and pitch hinges: armature, viscous damping, the pitch stops, Coulomb friction."""
    dt = params.timestep
    yaw = spec.joint("yaw")
    yaw.armature = params.Jy
    _set_damping(yaw, params.Dy)
    pitch = spec.joint("pitch")
    pitch.armature = params.Jp
    _set_damping(pitch, params.Dp)
    pitch.range = [params.pitch_min, params.pitch_max]
    # Coulomb (bearing) friction: MuJoCo's frictionloss, a dry-friction constraint of
    # magnitude F per joint (0 in both presets: eqs. (4)-(5) have none).
    yaw.frictionloss = params.coulomb_yaw
    pitch.frictionloss = params.coulomb_pitch
    for joint in (yaw, pitch):
        # MuJoCo regularises dry friction: it opposes the velocity v once b |v| exceeds
        # the acceleration it resists, with b = 2 / timeconst. The shortest stable time
        # constant (2 dt) makes that band |v| < |qacc| dt (below 0.05 rad/s at 1 kHz).
        joint.solref_friction = [2.0 * dt, 1.0]


def _build_backlash(spec: mujoco.MjSpec, params: HeliParams) -> None:
    """The gear-slack chains of eq. (1) (module docstring): servo input range, clearance,
    near-massless driver and follower, the follower's hold and the deadbeat servo; their
    constants follow the physics step, or :data:`GEAR_STEP_FLOOR` where it is shorter."""
    dt = max(params.timestep, GEAR_STEP_FLOOR)   # the default step: params.timestep itself
    for ch, vmax in zip(_CHANNELS, params.voltage_limits, strict=True):
        servo = spec.actuator(f"{ch}_gear_servo")
        servo.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        if np.isfinite(vmax):  # just enough input to reach tau = +-vmax on either line
            servo.ctrlrange = [-vmax / params.kappa + params.B2,
                               vmax / params.kappa + params.B1]
        else:
            servo.ctrlrange = [-GEAR_INPUT_RAIL, GEAR_INPUT_RAIL]
    for ch in _CHANNELS:
        slack = spec.joint(f"{ch}_gear_slack")
        slack.range = [-params.kappa * params.B1, -params.kappa * params.B2]
        for jname in (f"{ch}_gear_drive", f"{ch}_gear_slack"):
            j = spec.joint(jname)
            j.armature = GEAR_MASS
            j.solref_limit = [-1.0 / dt**2, -2.0 / dt]
        for bname in (f"{ch}_gear_driver", f"{ch}_gear_follower"):
            spec.body(bname).mass = GEAR_MASS
        _set_damping(spec.tendon(f"{ch}_gear_output"), GEAR_HOLD_DAMPING * GEAR_MASS / dt)
        servo = spec.actuator(f"{ch}_gear_servo")
        gear = np.zeros(6)
        gear[0] = 1.0 / params.kappa
        servo.gear = gear
        kp = GEAR_MASS * params.kappa**2 / (GEAR_SERVO_EPS * dt**2)
        servo.set_to_position(kp=kp, kv=kp * dt)


def _build_rotors(spec: mujoco.MjSpec, params: HeliParams) -> None:
    """Turn the ideal rig of ``spec`` into the physical one (``structure = "physical"``).

    * The beam (``pitch_body``) becomes a rigid body: mass m, centre of mass (L, 0, -h),
      principal inertia ``beam_ixx, beam_iyy, beam_izz`` about it, its axes turned by
      ``beam_tilt`` about the pitch axis (nose-up positive). MuJoCo's mass matrix and bias
      forces then carry the pitch-dependent yaw inertia and every Coriolis term.
    * Each rotor body gets a spin hinge ``<rotor>_spin`` about its z axis and its inertia
      (``I`` about the axis, ``I/2`` across it: a disc), at its arm's distance.
    * The thrust tendons go; ``pitch_motor`` / ``yaw_motor`` become DC motors on the spin
      hinges, torque ``G ctrl - G Ke w`` (gain ``Kt/R``, affine velocity bias: the back-EMF,
      integrated implicitly by ``implicitfast``), acting between beam and rotor, so that
      their reaction on the beam and the gyroscopic torques come from the physics.
    * ``<rotor>_thrust`` and ``<rotor>_drag`` act on the hub site from the world (a site
      transmission without a reference site): thrust ``kT ctrl`` along the rotor axis and
      drag torque ``-kQ ctrl`` about it. The twin sets both ctrls to ``w|w|`` from the spin
      hinge's velocity before every physics step (MuJoCo's actuator gains are affine in
      ctrl, length and velocity, not quadratic in velocity).
    * ``<rotor>_thrust_reverse`` adds ``kT (r - 1) ctrl`` on the same site, its ctrl
      ``min(w|w|, 0)``: for w < 0 the thrust is ``r kT w|w|`` (``thrust_reverse_*`` = r).
    * ``pitch_air`` and ``yaw_air`` act on the pitch and yaw hinges with gain ``-c``
      (``beam_drag_*``), their ctrl ``q'|q'|`` of that hinge: the air's quadratic drag on
      the beam. MuJoCo's fluid model is not used for it: its inertia-based form acts on
      every body, the rotors' (1e-6 kg, I ~ 5e-5 kg m^2) equivalent boxes would be metres
      wide, and its ellipsoid form adds added-mass, lift and Magnus terms no AERO log
      identifies. :mod:`twin.plant.glue` is the glue of all these ctrls.
    * ``pitch_spring``: a fixed tendon on the pitch hinge with stiffness k and the deadband
      ``springlength = (-10, pitch_spring_from)``: the one-sided spring ``-k (theta - from)``
      above ``from`` (a soft upper stop), computed by MuJoCo's passive forces, no glue; built
      with k = 0 too (no force), so every physical model has one structure and calibrate
      fits k and from by per-set tendon fields.
    """
    beam = spec.body("pitch_body")
    beam.mass = params.m
    beam.ipos = [params.L, 0.0, -params.h]
    beam.inertia = [params.beam_ixx, params.beam_iyy, params.beam_izz]
    # principal axes turned by beam_tilt about the pitch axis (0, -1, 0): nose-up positive
    half = 0.5 * params.beam_tilt
    beam.iquat = [np.cos(half), 0.0, -np.sin(half), 0.0]
    for name in ("pitch_thrust", "yaw_thrust"):
        spec.delete(spec.tendon(name))
    for ch in _CHANNELS:
        spec.delete(spec.actuator(f"{ch}_motor"))
    rotors = (
        # (rotor, channel, hub position in the beam frame, thrust sign along the body z)
        ("main_rotor", "pitch", [params.rotor_arm_pitch, 0.0, 0.0], 1.0),
        ("tail_rotor", "yaw", [-params.rotor_arm_yaw, 0.0, 0.0], -1.0),
    )
    for rotor, ch, pos, thrust_sign in rotors:
        _add_rotor(spec, params, rotor, ch, pos, thrust_sign)
    for ch in _CHANNELS:
        air = spec.add_actuator(name=f"{ch}_air", target=ch, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        air.gainprm[0] = -getattr(params, f"beam_drag_{ch}")
    # a deadband tendon spring: no force while theta <= pitch_spring_from, -k (theta - from)
    # above (MuJoCo's springlength pair; stiffness is its polynomial k1, k2, k3). Built with
    # k = 0 too, so that every physical model has one structure: calibrate's batch runs sets
    # with and without the spring side by side (per-set tendon fields, not another model)
    spring = spec.add_tendon(name="pitch_spring")
    spring.wrap_joint("pitch", 1.0)
    spring.stiffness = [params.pitch_spring, 0.0, 0.0]
    spring.springlength = [-SPRING_FREE_BELOW, params.pitch_spring_from]


def _add_rotor(spec: mujoco.MjSpec, params: HeliParams, rotor: str, ch: str,
               pos: list[float], thrust_sign: float) -> None:
    """One rotor of :func:`_build_rotors`: its body and spin hinge on the beam, its DC
    motor, its thrust, drag and reverse-thrust site actuators on the hub, and its speed
    sensor (channel ``ch``: ``"pitch"`` for the main rotor, ``"yaw"`` for the tail)."""
    inertia = getattr(params, f"rotor_inertia_{ch}")
    body = spec.body(rotor)
    body.pos = pos
    body.mass = ROTOR_MASS
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = [0.5 * inertia, 0.5 * inertia, inertia]
    body.explicitinertial = True
    body.add_joint(name=f"{rotor}_spin", type=mujoco.mjtJoint.mjJNT_HINGE,
                   axis=[0.0, 0.0, 1.0])
    gain = getattr(params, f"motor_gain_{ch}")
    motor = spec.add_actuator(name=f"{ch}_motor", target=f"{rotor}_spin",
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
    motor.gainprm[0] = gain
    motor.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    motor.biasprm[2] = -gain * getattr(params, f"motor_emf_{ch}")
    vmax = params.voltage_limits[_CHANNELS.index(ch)]
    if np.isfinite(vmax):
        motor.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        motor.ctrlrange = [-vmax, vmax]
    hub = rotor.replace("_rotor", "_hub")
    k_t = getattr(params, f"thrust_{ch}")
    for kind, coef, gear in (
            ("thrust", k_t, [0, 0, thrust_sign, 0, 0, 0]),
            ("drag", getattr(params, f"drag_{ch}"), [0, 0, 0, 0, 0, -1.0]),
            ("thrust_reverse", k_t * (getattr(params, f"thrust_reverse_{ch}") - 1.0),
             [0, 0, thrust_sign, 0, 0, 0])):
        act = spec.add_actuator(name=f"{rotor}_{kind}", target=hub,
                                trntype=mujoco.mjtTrn.mjTRN_SITE)
        act.gainprm[0] = coef
        act.gear = gear
    spec.add_sensor(name=f"{rotor}_speed", type=mujoco.mjtSensor.mjSENS_JOINTVEL,
                    objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=f"{rotor}_spin")


def build_model(params: HeliParams, *, backlash: bool = True,
                lock: str | None = None, scene: bool = False) -> mujoco.MjModel:
    """Compile :func:`build_spec` into an ``MjModel``."""
    return build_spec(params, backlash=backlash, lock=lock, scene=scene).compile()


def set_lock_angle(model: mujoco.MjModel, lock: str | None, angle: float) -> None:
    """Hold the locked joint of ``model`` (built with ``lock``) at ``angle``, rad."""
    if lock is not None:
        model.eq_data[model.equality(f"{lock}_lock").id, 0] = angle


@dataclass(frozen=True)
class ModelIndex:
    """Named addresses into ``MjData`` arrays, resolved once by element name.

    Each field is a ``(pitch, yaw)`` pair of Python ints: cheap to use one by one on the
    step path, and a valid fancy index inside a numpy index tuple (``ctrl[:, idx.motor]``).
    On a 1-D array index with a list (``qpos[list(idx.qpos)]``): a bare tuple would be read
    as one multi-dimensional index.
    """

    qpos: tuple[int, int]            #: qpos addresses of the pitch and yaw hinges
    dof: tuple[int, int]             #: dof addresses of the pitch and yaw hinges
    motor: tuple[int, int]           #: actuator ids of pitch_motor, yaw_motor
    servo: tuple[int, int] | None    #: actuator ids of the gear servos; None without backlash
    drive: tuple[int, int] | None    #: qpos addresses of the gear drivers
    slack: tuple[int, int] | None    #: qpos addresses of the gear slack joints
    #: dof addresses of the rotor spin hinges (main, tail); None in the ideal structure
    spin: tuple[int, int] | None = None
    #: actuator ids (main thrust, main drag, tail thrust, tail drag); None when ideal
    aero: tuple[int, int, int, int] | None = None
    #: actuator ids of the reverse-thrust corrections (main, tail); None when ideal
    reverse: tuple[int, int] | None = None
    #: actuator ids of the beam's air drag on the (pitch, yaw) hinges; None when ideal
    air: tuple[int, int] | None = None

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndex:
        """Resolve every address by element name."""

        def pair(f: Callable[[str], int], fmt: str) -> tuple[int, int]:
            return int(f(fmt.format(_CHANNELS[0]))), int(f(fmt.format(_CHANNELS[1])))

        def jq(name: str) -> int:
            return model.jnt_qposadr[model.joint(name).id]

        def jd(name: str) -> int:
            return model.jnt_dofadr[model.joint(name).id]

        def act(name: str) -> int:
            return model.actuator(name).id

        has_gear = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "pitch_gear_slack") >= 0
        physical = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "main_rotor_spin") >= 0
        return cls(
            spin=(int(jd("main_rotor_spin")), int(jd("tail_rotor_spin"))) if physical else None,
            aero=tuple(int(act(f"{r}_{k}")) for r in ROTORS for k in ("thrust", "drag"))
            if physical else None,
            reverse=(int(act("main_rotor_thrust_reverse")), int(act("tail_rotor_thrust_reverse")))
            if physical else None,
            air=pair(act, "{}_air") if physical else None,
            qpos=pair(jq, "{}"),
            dof=pair(jd, "{}"),
            motor=pair(act, "{}_motor"),
            servo=pair(act, "{}_gear_servo") if has_gear else None,
            drive=pair(jq, "{}_gear_drive") if has_gear else None,
            slack=pair(jq, "{}_gear_slack") if has_gear else None,
        )
