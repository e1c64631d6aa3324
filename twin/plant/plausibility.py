"""Plausibility of a parameter file: values that pass every rule but cannot all be true.

:class:`~twin.plant.params.HeliParams` checks each field alone (``Jp > 0``...). A file can
pass those and still be impossible: ``Jp = 384`` kg m^2 (a value in kg cm^2 or g cm^2 typed
as kg m^2) on a rig of ``m = 1.4`` kg runs until a breach at 0.6 s. These checks compare
the fields with each other and name the likely unit slip. They warn
(:class:`ParameterWarning`); they never refuse the file: a strange rig may be real.

The bounds:

- an inertia (``Jp``, ``Jy``, the beam's and the rotors') above ``10 m r^2``, with ``r`` the
  largest of the file's lengths and :data:`BENCH_REACH_M` (all the moving mass at the tip of
  the longest arm, ten times over);
- a mass above :data:`MAX_MASS_KG`;
- a length (``L``, ``h``, the rotor arms) above :data:`MAX_LENGTH_M`.

One check refuses (:func:`unrunnable`, raised by ``load_params`` for a file): a set whose
plant MuJoCo cannot integrate at all, its acceleration at rest not finite or beyond
:data:`MAX_ACCEL` (``m = 1e308``: m g L overflows). Such a file ran into the first step and
ended as "annibocc: non-finite u_d" or an internal OverflowError, naming neither the file
nor the field; the refusal names both.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ParameterWarning", "implausible", "unrunnable", "peak_accel", "BENCH_REACH_M",
           "MAX_MASS_KG", "MAX_LENGTH_M", "MAX_ACCEL"]

#: The reach of a bench 2-DOF rig's arm from its pivot, m (Quanser's rotors sit at 0.16 to
#: 0.24 m); the inertia bound uses it when the file's own lengths are shorter.
BENCH_REACH_M = 0.5
#: Heaviest plausible beam, kg.
MAX_MASS_KG = 20.0
#: Longest plausible arm or offset, m.
MAX_LENGTH_M = 2.0
#: Inertia bound's margin over ``m r^2``.
INERTIA_MARGIN = 10.0
#: The largest acceleration MuJoCo integrates, rad/s^2 (its mjMAXVAL): beyond it the first
#: step stops with mjWARN_BADQACC.
MAX_ACCEL = 1e10
#: The input of :func:`peak_accel` on a motor without a voltage limit, V (a bench amplifier's).
UNLIMITED_CHECK_V = 24.0
#: The rotor speed of :func:`peak_accel` (the physical structure), rad/s: above the AEROs'
#: top speed at full voltage (about 400 rad/s).
CHECK_ROTOR_SPEED = 500.0
#: Fields that do not enter the plant's accelerations (:func:`unrunnable` does not blame them).
_NOT_DYNAMIC = ("control_rate_hz", "physics_substeps", "encoder_counts_pitch",
                "encoder_counts_yaw", "rate_filter_rad_s", "kappa", "B1", "B2")

_INERTIAS = ("Jp", "Jy", "beam_ixx", "beam_iyy", "beam_izz", "rotor_inertia_pitch",
             "rotor_inertia_yaw")
_LENGTHS = ("L", "h", "rotor_arm_pitch", "rotor_arm_yaw")
#: Unit slips: (unit typed, factor to SI) per kind.
_SLIPS = {"inertia": (("kg cm^2", 1e-4), ("g cm^2", 1e-7), ("g mm^2", 1e-9), ("kg mm^2", 1e-6)),
          "mass": (("g", 1e-3),),
          "length": (("mm", 1e-3), ("cm", 1e-2))}


class ParameterWarning(UserWarning):
    """A parameter file whose values are mutually implausible (the run goes ahead)."""


def _slips(kind: str, value: float, limit: float) -> str:
    """``"in kg cm^2 it would be 0.0384 kg m^2"``... for the slips that bring ``value``
    under ``limit``."""
    unit = {"inertia": "kg m^2", "mass": "kg", "length": "m"}[kind]
    fits = [f"in {name} it would be {value * f:.4g} {unit}" for name, f in _SLIPS[kind]
            if value * f <= limit]
    return ("; likely a unit slip: " + ", or ".join(fits[:2])) if fits else ""


def implausible(p: Any) -> list[str]:
    """One message per implausible value of ``p`` (a :class:`HeliParams`); empty if none."""
    out = []
    if p.m > MAX_MASS_KG:
        out.append(f"m = {p.m:g} kg is over {MAX_MASS_KG:g} kg for a bench rig's beam"
                   + _slips("mass", p.m, MAX_MASS_KG))
    for name in _LENGTHS:
        v = getattr(p, name, 0.0)
        if v > MAX_LENGTH_M:
            out.append(f"{name} = {v:g} m is over {MAX_LENGTH_M:g} m" + _slips("length", v,
                                                                              MAX_LENGTH_M))
    reach = max([BENCH_REACH_M] + [min(getattr(p, n, 0.0), MAX_LENGTH_M) for n in _LENGTHS])
    mass = min(p.m, MAX_MASS_KG)
    limit = INERTIA_MARGIN * mass * reach ** 2
    for name in _INERTIAS:
        v = getattr(p, name, 0.0)
        if v > limit:
            out.append(f"{name} = {v:g} kg m^2 is {v / (mass * reach ** 2):.3g} times what "
                       f"m = {mass:g} kg at r = {reach:g} m allows (m r^2 = "
                       f"{mass * reach ** 2:.3g} kg m^2)" + _slips("inertia", v, limit))
    return out


def peak_accel(p: Any) -> float:
    """The largest |acceleration| of ``p``'s plant (MuJoCo's qacc of every joint, the gear
    removed), rad/s^2: at the rest pose and at level, the rig still, each sign pair of the
    full input (the voltage limit, else :data:`UNLIMITED_CHECK_V`) on the motors and, in the
    physical structure, the rotors at rest and at +-:data:`CHECK_ROTOR_SPEED`. ``inf`` where
    a value is not finite, overflows, or the model does not compile."""
    import math

    import mujoco
    import numpy as np

    from twin.plant.glue import set_air_ctrl
    from twin.plant.model_builder import ModelIndex, build_model

    try:
        model = build_model(p, backlash=False)
        data = mujoco.MjData(model)
        idx = ModelIndex.of(model)
        volts = [v if math.isfinite(v) else UNLIMITED_CHECK_V for v in p.voltage_limits]
        speeds = (0.0, CHECK_ROTOR_SPEED) if idx.spin is not None else (0.0,)
        peak = 0.0
        for theta in (p.rest_pitch, 0.0):
            for sp in (1.0, -1.0):
                for sy in (1.0, -1.0):
                    for w in speeds:
                        mujoco.mj_resetData(model, data)
                        data.qpos[idx.qpos[0]] = theta
                        data.ctrl[list(idx.motor)] = (sp * volts[0], sy * volts[1])
                        if idx.spin is not None:
                            data.qvel[list(idx.spin)] = (sp * w, sy * w)
                            set_air_ctrl(idx, data.qvel, data.ctrl)
                        mujoco.mj_forward(model, data)
                        qacc = np.abs(data.qacc)
                        if not np.all(np.isfinite(qacc)):   # (max() passes a NaN by)
                            return math.inf
                        peak = max(peak, float(qacc.max()))
    except (ArithmeticError, ValueError):   # an overflow in a formula, a model refused
        return math.inf
    return peak


def unrunnable(p: Any) -> str | None:
    """Why MuJoCo cannot integrate ``p``'s plant, naming the field(s) to blame: its
    :func:`peak_accel` is not finite or above :data:`MAX_ACCEL`; None if it can.

    A field is to blame if putting back a preset's value (``paper``'s, or ``quanser-aero``'s
    for the physical structure) makes the plant integrable; where no one field does, the
    two farthest from it (by orders of magnitude)."""
    import dataclasses
    import math

    from twin.plant.params import PRESETS, ParameterError

    peak = peak_accel(p)
    if peak <= MAX_ACCEL:
        return None
    ref = PRESETS["quanser-aero" if p.physical else "paper"]
    numeric = [f.name for f in dataclasses.fields(p) if f.name not in _NOT_DYNAMIC
               and type(getattr(p, f.name)) in (int, float)
               and type(getattr(ref, f.name)) in (int, float)
               and getattr(p, f.name) != getattr(ref, f.name)]
    blamed = []
    for name in numeric:
        try:
            if peak_accel(p.replace(**{name: getattr(ref, name)})) <= MAX_ACCEL:
                blamed.append(name)
        except ParameterError:   # the preset's value breaks another field's rule
            continue

    def distance(name: str) -> float:
        v, r = abs(float(getattr(p, name))), abs(float(getattr(ref, name))) or 1.0
        return abs(math.log10(v / r)) if v > 0 else 0.0

    if not blamed:
        blamed = sorted(numeric, key=distance, reverse=True)[:2]
    what = " and ".join(f"field {n!r} = {getattr(p, n)!r}" for n in blamed)
    verb = "makes" if len(blamed) == 1 else "make"
    return (f"{what} {verb} the plant's acceleration {peak:.3g} rad/s^2 at rest under the "
            f"full input, beyond the {MAX_ACCEL:g} rad/s^2 MuJoCo integrates: the twin "
            "cannot run it (a unit slip, or digits too many?)")
