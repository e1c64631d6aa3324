"""Physical parameter sets (presets) of the 2-DOF helicopter twin.

Every physical number of the twin has its home here or in ``models/heli2dof.xml``
(whose defaults equal the ``paper`` preset; a test holds them together). Parameters
are a frozen dataclass that is passed explicitly; they reach MuJoCo only through
:func:`twin.plant.model_builder.build_model` (``mujoco.MjSpec``).

Presets
-------
``paper``
    Zhao et al. (2023), section 4.1 (equal to the original Quanser Aero figures).
    No voltage limits (the paper's simulation is unsaturated), no encoders.
``quanser-heli``
    Quanser 2-DOF Helicopter laboratory manual, Table 2: gains, inertias, frictions,
    voltage limits (pitch +/-24 V, yaw +/-15 V), 1 kHz QUARC rate, encoders of 4096
    (pitch) and 8192 (yaw) counts/rev, rest pitch -40.5 deg. Its backlash is the
    paper's (an assumption: Quanser publishes none).

Every field is declared once, with its section, unit, rule and meaning, as a
:func:`controllers.parameters.param` field: the plant and backlash fields in
:class:`controllers.model.HeliModel`, which :class:`HeliParams` extends with the rig's
limits, sensors, timing and pose. Validation, the TOML layout, the perturbed fields and the
table in ``help(HeliParams)`` all derive from those declarations.

TOML layout: ``name`` and ``source`` at the top, then one table per section (``[plant]``,
``[backlash]``, ``[limits]``, ``[sensors]``, ``[timing]``, ``[pose]``) holding that
section's fields; SI units, angles in rad; every key optional except the plant's
required fields.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.model import HeliModel
from controllers.parameters import (
    ParameterError,
    Rule,
    check_fields,
    field_table,
    param,
    sections,
    specs,
    uncertain_fields,
)

__all__ = ["HeliParams", "ParameterError", "PRESETS", "PRESET_NAMES", "load_params",
           "resolve_params", "STRUCTURES", "ROTOR_SPEED_SENSORS"]


_POS = Rule(">", 0.0)
#: Plant structures: ``ideal`` writes eqs. (4)-(5) into MuJoCo; ``physical`` models the rig
#: as bodies, rotors on hinges and DC motors (models/README.md).
STRUCTURES = ("ideal", "physical")
#: How a rig measures its rotor speeds.
ROTOR_SPEED_SENSORS = ("none", "tachometer")
#: Mass of each rotor body in the physical structure, kg: negligible, since the beam's mass m
#: includes the motors and propellers; only their spin inertia lives on the rotor bodies.
ROTOR_MASS = 1e-6
#: Fields that the physical structure needs strictly positive.
_PHYSICAL_POSITIVE = ("beam_iyy", "beam_izz", "rotor_arm_pitch", "rotor_arm_yaw",
                      "motor_gain_pitch", "motor_gain_yaw", "motor_emf_pitch",
                      "motor_emf_yaw", "rotor_inertia_pitch", "rotor_inertia_yaw",
                      "thrust_pitch", "thrust_yaw")
#: The nominal model's L for a physical beam with L <= 0 (eqs. (4)-(5) need L > 0), m.
NOMINAL_L_FLOOR = 1e-7
_PITCH_STOP = math.radians(40.5)   # Quanser 2-DOF Helicopter manual: stops at +-40.5 deg
#: Fastest physics rate a parameter set may ask for (control_rate_hz * physics_substeps), Hz:
#: a 1 us step. It bounds a run's work: a million MuJoCo steps per second of rig time
#: (physics_substeps = 1e9 kept a 0.01 s simulate stepping for more than 10 minutes). It is
#: checked before the other rules because one of them still goes as 1 / dt^2: the pitch
#: spring's stiffness bound, inertia / (4 dt^2), divides by zero at a rate of 1e308 (dt^2
#: underflows to 0). The gear's constants no longer follow dt below
#: twin.plant.model_builder.GEAR_STEP_FLOOR (1 ms: they keep the 1 ms step's), so its
#: 1 / dt^2 terms are not what this limits.
MAX_PHYSICS_RATE_HZ = 1e6
#: Largest backlash slope kappa (1: tau per input volt; the presets' are 0.8 and 1): the
#: gear servo's gain ~ kappa^2 / dt^2 overflows a float far beyond it.
MAX_KAPPA = 1e3


@dataclass(frozen=True, kw_only=True)
class HeliParams(HeliModel):
    """Complete parameter set of one rig: the plant model plus its limits, sensors, timing.

    The fields of :class:`~controllers.model.HeliModel` (plant, backlash) come first. All
    fields are keyword-only; construction validates them and raises
    :class:`ParameterError` naming the first field that breaks its rule. The table of
    fields:

"""

    # L is HeliModel's field with the rule moved to __post_init__: eqs. (4)-(5) need L > 0
    # (the ideal structure), while a physical beam may have its centre of mass behind the
    # pitch axis (L < 0), as unit F's free swing asks (models/README.md).
    L: float = param(section="plant", unit="m", ref="eq. 4", uncertain=True,
                     doc="centre-of-mass distance from the pivot along the arm: > 0 in the "
                         "ideal structure; any sign in the physical one (< 0: behind the axis)")
    # Terms of real rigs beyond eqs. (4)-(5), each zero by default so that the paper's
    # plant stays exact. The controllers' nominal model (HeliModel) omits them.
    h: float = param(
        section="plant", unit="m", default=0.0,
        doc="centre-of-mass offset below the pitch axis, |h| < 1 m (pendulum torque "
            "m g h sin(theta), the Quanser AERO's K_sp)")
    coulomb_pitch: float = param(
        section="plant", unit="N m", rule=Rule(">=", 0.0), default=0.0,
        doc="Coulomb (dry bearing) friction torque about the pitch axis")
    coulomb_yaw: float = param(
        section="plant", unit="N m", rule=Rule(">=", 0.0), default=0.0,
        doc="Coulomb (dry bearing) friction torque about the yaw axis")
    # The physical structure (structure = "physical"): the beam as a rigid body, and two
    # rotors on their own hinges driven by DC motors (see models/README.md). Unused, and 0,
    # in the ideal structure, whose thrust is K V (eqs. (4)-(5)).
    structure: str = param(
        section="plant", unit="", default="ideal",
        doc="'ideal' (eqs. (4)-(5): thrust K V on the hinges) or 'physical' (rigid beam, "
            "rotors on hinges, DC motors, thrust and drag ~ w|w|)")
    beam_ixx: float = param(
        section="beam", unit="kg m^2", rule=Rule(">=", 0.0), default=0.0,
        doc="beam inertia about its centre of mass, along the arm (physical)")
    beam_iyy: float = param(
        section="beam", unit="kg m^2", rule=Rule(">=", 0.0), default=0.0,
        doc="beam inertia about its centre of mass, about the pitch axis (physical)")
    beam_izz: float = param(
        section="beam", unit="kg m^2", rule=Rule(">=", 0.0), default=0.0,
        doc="beam inertia about its centre of mass, about the beam's normal (yaw at "
            "level) (physical)")
    beam_tilt: float = param(
        section="beam", unit="rad", default=0.0,
        doc="tilt of the beam's principal inertia axes about the pitch axis, nose-up "
            "positive, from the beam frame (x to the main rotor), |tilt| < pi/2 (physical)")
    beam_drag_pitch: float = param(
        section="beam", unit="N m s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="the air's drag on the beam about the pitch hinge: torque -c theta' |theta'| "
            "(physical)")
    beam_drag_yaw: float = param(
        section="beam", unit="N m s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="the air's drag on the beam about the yaw hinge: torque -c psi' |psi'| "
            "(physical)")
    rotor_arm_pitch: float = param(
        section="rotors", unit="m", rule=Rule(">=", 0.0), default=0.0,
        doc="distance of the main (front, Vp) rotor hub from the pitch axis (physical)")
    rotor_arm_yaw: float = param(
        section="rotors", unit="m", rule=Rule(">=", 0.0), default=0.0,
        doc="distance of the tail (back, Vy) rotor hub from the pitch axis (physical)")
    motor_gain_pitch: float = param(
        section="rotors", uncertain=True, unit="N m/V", rule=Rule(">=", 0.0), default=0.0,
        doc="main motor Kt/R: stall torque per volt (physical)")
    motor_gain_yaw: float = param(
        section="rotors", uncertain=True, unit="N m/V", rule=Rule(">=", 0.0), default=0.0,
        doc="tail motor Kt/R: stall torque per volt (physical)")
    motor_emf_pitch: float = param(
        section="rotors", uncertain=True, unit="V s/rad", rule=Rule(">=", 0.0), default=0.0,
        doc="main motor back-EMF constant Ke (physical)")
    motor_emf_yaw: float = param(
        section="rotors", uncertain=True, unit="V s/rad", rule=Rule(">=", 0.0), default=0.0,
        doc="tail motor back-EMF constant Ke (physical)")
    rotor_inertia_pitch: float = param(
        section="rotors", uncertain=True, unit="kg m^2", rule=Rule(">=", 0.0), default=0.0,
        doc="main rotor (motor armature and propeller) inertia about its spin axis "
            "(physical)")
    rotor_inertia_yaw: float = param(
        section="rotors", uncertain=True, unit="kg m^2", rule=Rule(">=", 0.0), default=0.0,
        doc="tail rotor inertia about its spin axis (physical)")
    thrust_pitch: float = param(
        section="rotors", uncertain=True, unit="N s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="main rotor thrust coefficient kT: thrust kT w|w| along beam +z (physical)")
    thrust_yaw: float = param(
        section="rotors", uncertain=True, unit="N s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="tail rotor thrust coefficient kT: thrust kT w|w| along beam -y (physical)")
    thrust_reverse_pitch: float = param(
        section="rotors", uncertain=True, unit="1", rule=_POS, default=1.0,
        doc="main rotor's reverse-thrust ratio: for w < 0 the thrust is "
            "thrust_reverse_pitch * thrust_pitch * w|w| (a propeller is not symmetric) "
            "(physical)")
    thrust_reverse_yaw: float = param(
        section="rotors", uncertain=True, unit="1", rule=_POS, default=1.0,
        doc="tail rotor's reverse-thrust ratio (as thrust_reverse_pitch) (physical)")
    drag_pitch: float = param(
        section="rotors", uncertain=True, unit="N m s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="main rotor drag-torque coefficient kQ: air torque -kQ w|w| (physical)")
    drag_yaw: float = param(
        section="rotors", uncertain=True, unit="N m s^2/rad^2", rule=Rule(">=", 0.0), default=0.0,
        doc="tail rotor drag-torque coefficient kQ (physical)")
    v_max_pitch: float | None = param(
        section="limits", unit="V", rule=_POS, default=None,
        doc="amplifier voltage limit of the pitch motor (none = unlimited)")
    v_max_yaw: float | None = param(
        section="limits", unit="V", rule=_POS, default=None,
        doc="amplifier voltage limit of the yaw motor (none = unlimited)")
    pitch_min: float = param(
        section="limits", unit="rad", rule=Rule(">", -math.pi / 2, "-pi/2"),
        default=-_PITCH_STOP, doc="lower mechanical pitch stop")
    pitch_max: float = param(
        section="limits", unit="rad", rule=Rule("<", math.pi / 2, "pi/2"),
        default=_PITCH_STOP, doc="upper mechanical pitch stop")
    pitch_spring: float = param(
        section="limits", unit="N m/rad", rule=Rule(">=", 0.0), default=0.0,
        doc="stiffness k of a one-sided spring on the pitch hinge: torque "
            "-k (theta - pitch_spring_from) above pitch_spring_from, none below (a soft "
            "upper stop, a cable pulled taut; physical; 0 = none)")
    pitch_spring_from: float = param(
        section="limits", unit="rad", default=0.0,
        doc="pitch angle above which the one-sided pitch spring acts (physical)")
    encoder_counts_pitch: int | None = param(
        section="sensors", unit="counts/rev", rule=_POS, default=None,
        doc="pitch encoder resolution (none = exact)")
    encoder_counts_yaw: int | None = param(
        section="sensors", unit="counts/rev", rule=_POS, default=None,
        doc="yaw encoder resolution (none = exact)")
    rate_filter_rad_s: float | None = param(
        section="sensors", unit="rad/s", rule=_POS, default=None,
        doc="cutoff w of the encoder-rate filter w s/(s+w) (none = no filter)")
    rotor_speed_sensor: str = param(
        section="sensors", unit="", default="none",
        doc="'tachometer': the rig measures both rotor speeds (physical structure only); "
            "'none'")
    control_rate_hz: float = param(
        section="timing", unit="Hz", rule=_POS, default=1000.0,
        doc="control (and sensor) rate")
    physics_substeps: int = param(
        section="timing", unit="1", rule=Rule(">=", 1), default=1,
        doc="MuJoCo steps per control period")
    rest_pitch: float = param(
        section="pose", unit="rad", default=-_PITCH_STOP,
        doc="pitch angle resting on the lower stop, within [pitch_min, pitch_max]")
    name: str = param(section=None, unit="", default="custom", doc="name of the set")
    source: str = param(section=None, unit="", default="",
                        doc="where the numbers come from")

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_relations()

    def _check_relations(self) -> None:
        """The rules that relate fields (every field's own rule is checked before)."""
        if self.control_rate_hz * self.physics_substeps > MAX_PHYSICS_RATE_HZ:  # first: the
            name = "physics_substeps" if self.physics_substeps > 1 else "control_rate_hz"
            raise ParameterError(                         # rules below use the timestep
                f"field '{name}' must keep the physics step 1 / (control_rate_hz * "
                f"physics_substeps) >= {1.0 / MAX_PHYSICS_RATE_HZ:g} s, got "
                f"{getattr(self, name)!r} (a step of {self.timestep:.3g} s)")
        relations = [
            ("kappa", self.kappa <= MAX_KAPPA, f"must be <= {MAX_KAPPA:g} (the backlash "
             "slope, tau per input volt; the presets' are 0.8 and 1)"),
            ("pitch_max", self.pitch_max > self.pitch_min, "must be > pitch_min"),
            ("rest_pitch", self.pitch_min <= self.rest_pitch <= self.pitch_max,
             "must lie within [pitch_min, pitch_max]"),
            ("h", abs(self.h) < 1.0, "must lie within (-1, 1) m"),
            ("structure", self.structure in STRUCTURES,
             f"must be one of {', '.join(map(repr, STRUCTURES))}"),
            ("rotor_speed_sensor", self.rotor_speed_sensor in ROTOR_SPEED_SENSORS,
             f"must be one of {', '.join(map(repr, ROTOR_SPEED_SENSORS))}"),
        ]
        if self.physical:
            missing = [n for n in _PHYSICAL_POSITIVE if not getattr(self, n) > 0.0]
            if missing:
                raise ParameterError(
                    f"field '{missing[0]}' must be > 0 in the physical structure, got "
                    f"{getattr(self, missing[0])!r} (missing or not > 0: "
                    f"{', '.join(missing)}; they live in the [beam] and [rotors] tables, "
                    "models/README.md says what each is)")
            beam = (self.beam_ixx, self.beam_iyy, self.beam_izz)
            relations.append(("beam_ixx", all(2.0 * b <= sum(beam) * (1 + 1e-9) for b in beam),
                              "beam_ixx, beam_iyy, beam_izz must satisfy the triangle "
                              "inequality of an inertia tensor (each <= the sum of the "
                              "others)"))
            relations.append(("L", abs(self.L) < 1.0, "must lie within (-1, 1) m"))
            relations.append(("beam_tilt", abs(self.beam_tilt) < math.pi / 2,
                              "must lie within (-pi/2, pi/2)"))
            relations += self._pitch_spring_relations()
        else:
            relations.append(("L", self.L > 0.0, "must be > 0 (eq. 4) in the ideal structure "
                              "(a centre of mass behind the axis needs structure = "
                              "'physical')"))
            relations.append(("rotor_speed_sensor", self.rotor_speed_sensor == "none",
                              "must be 'none' in the ideal structure (it has no rotors)"))
            relations.append(("pitch_spring", self.pitch_spring == 0.0,
                              "must be 0 in the ideal structure (eqs. (4)-(5) have no "
                              "spring; structure = 'physical' has it)"))
        for name, ok, rule in relations:
            if not ok:
                raise ParameterError(f"field '{name}' {rule}, got {getattr(self, name)!r}")

    def _pitch_spring_relations(self) -> list[tuple[str, bool, str]]:
        """The one-sided pitch spring's rules (physical structure): ``(field, ok, rule)``.

        * ``pitch_spring_from <= pitch_max``: a spring that starts above the upper stop never
          acts, which is a frame or sign mistake, not a model;
        * ``pitch_spring <= J / (4 dt^2)`` (J the pitch inertia about the hinge, kg m^2; dt
          the physics timestep, s): MuJoCo applies a tendon's stiffness explicitly, and a
          spring whose angular frequency sqrt(k / J) exceeds 2 / dt diverges in a few steps
          (``mjWARN_BADQACC``; with unit D's explicit air drag already at 1.2 / dt). The
          bound keeps sqrt(k / J) dt <= 0.5, a spring period of at least 4 pi steps.
        """
        from twin.plant.equations import pitch_inertia, pitch_inertia_formula

        inertia = pitch_inertia(self)
        limit = inertia / (4.0 * self.timestep**2)
        return [
            ("pitch_spring_from", self.pitch_spring_from <= self.pitch_max,
             f"must be <= pitch_max = {self.pitch_max!r} rad (a one-sided spring above the "
             "upper stop never acts: is it in the log's frame?)"),
            ("pitch_spring", self.pitch_spring <= limit,
             f"must be <= J / (4 dt^2) = {limit:.4g} N m/rad (J = {inertia:.4g} kg m^2, "
             f"{pitch_inertia_formula(self)}; dt = {self.timestep:.4g} s, the physics "
             "timestep): a stiffer spring makes MuJoCo's explicit spring force diverge"),
        ]

    # ------------------------------------------------------------------ derived
    @property
    def physical(self) -> bool:
        """Whether the rig is the physical structure (rotors, motors, rigid beam)."""
        return self.structure == "physical"

    @property
    def tachometers(self) -> bool:
        """Whether the rig measures its rotor speeds."""
        return self.rotor_speed_sensor == "tachometer"

    @property
    def control_period(self) -> float:
        """Control period, s."""
        return 1.0 / self.control_rate_hz

    @property
    def timestep(self) -> float:
        """MuJoCo physics timestep, s."""
        return self.control_period / self.physics_substeps

    @property
    def voltage_limits(self) -> np.ndarray:
        """[Vp_max, Vy_max] in V; ``inf`` where the preset has no limit."""
        return np.array([
            math.inf if self.v_max_pitch is None else self.v_max_pitch,
            math.inf if self.v_max_yaw is None else self.v_max_yaw,
        ])

    @property
    def encoder_resolution(self) -> np.ndarray:
        """Angle quantum [pitch, yaw] in rad; 0 where the preset has no encoder."""
        return np.array([
            0.0 if n is None else 2.0 * math.pi / n
            for n in (self.encoder_counts_pitch, self.encoder_counts_yaw)
        ])

    def model(self) -> HeliModel:
        """The rigid-body model of eqs. (4)-(5) that these parameters define.

        For the physical structure it is the controllers' nominal approximation: ``Jp``
        and ``Jy`` gain the beam's and rotors' inertia about each axis at level (so that
        ``Jp + m L^2`` and ``Jy + m L^2`` are the rig's pitch and yaw inertia there), and
        ``K`` are the preset's linear gains; the rotor lag, the quadratic thrust and the
        pendulum are what the nominal model leaves out.
        """
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(HeliModel)}
        if self.physical:
            ip, iy = self.rotor_inertia_pitch, self.rotor_inertia_yaw
            arms = ROTOR_MASS * (self.rotor_arm_pitch**2 + self.rotor_arm_yaw**2)
            fields["Jp"] = self.Jp + self.beam_iyy + self.m * self.h**2 + 0.5 * ip + iy + arms
            s2 = math.sin(self.beam_tilt) ** 2          # the beam's yaw inertia at level
            beam_yaw = self.beam_izz + (self.beam_ixx - self.beam_izz) * s2
            fields["Jy"] = self.Jy + beam_yaw + ip + 0.5 * iy + arms
            # eqs. (4)-(5) need L > 0: a beam whose centre of mass is behind the axis gets
            # the floor (its gravity torque m g L is then the nominal model's error)
            fields["L"] = max(self.L, NOMINAL_L_FLOOR)
        return HeliModel(**fields)

    def with_nominal_gains(self) -> HeliParams:
        """A physical rig with its nominal gains K recomputed from its rotor constants (the
        secant gains of :func:`twin.plant.rotors.secant_gains`); an ideal rig unchanged.

        Calibrate calls it on a fitted physical rig, so that the controllers' nominal model
        follows the fitted rotors.
        """
        if not self.physical:
            return self
        from twin.plant.rotors import secant_gains

        kpp, kpy, kyp, kyy = secant_gains(
            arm_pitch=self.rotor_arm_pitch, arm_yaw=self.rotor_arm_yaw,
            gain_pitch=self.motor_gain_pitch, gain_yaw=self.motor_gain_yaw,
            emf_pitch=self.motor_emf_pitch, emf_yaw=self.motor_emf_yaw,
            thrust_pitch=self.thrust_pitch, thrust_yaw=self.thrust_yaw,
            drag_pitch=self.drag_pitch, drag_yaw=self.drag_yaw)
        return self.replace(Kpp=kpp, Kpy=kpy, Kyp=kyp, Kyy=kyy)

    def replace(self, **changes: Any) -> HeliParams:
        """A copy with ``changes`` applied and validated.

        The same rules as construction, the same first error: this set's fields passed
        their own rules when it was made, so the copy checks the changed fields' own rules
        (type, finiteness, bound) and every rule that relates fields (a fit makes
        thousands of copies that differ in a few values). A change of the thrust gains
        ``K`` (whose matrix must not be singular) or of a field that is not a parameter
        goes through ``dataclasses.replace``, which validates every field."""
        order, names = _field_names()
        if type(self) is not HeliParams or not changes.keys() <= names or not \
                changes.keys().isdisjoint(_GAINS):
            return dataclasses.replace(self, **changes)
        new = object.__new__(HeliParams)
        values = self.__dict__                  # (and no cached property of this set)
        new.__dict__.update({n: changes[n] if n in changes else values[n] for n in order})
        check_fields(new, changes.keys())
        new._check_relations()
        return new

    def perturbed(self, rng: np.random.Generator, fraction: float = 0.2) -> HeliParams:
        """A copy whose plant constants are scaled by independent factors in [1-f, 1+f].

        Parameters
        ----------
        rng
            Random generator (passed in; no global state).
        fraction
            Half-width of the uniform relative perturbation, 1.
        """
        names = uncertain_fields(type(self))
        factors = rng.uniform(1.0 - fraction, 1.0 + fraction, size=len(names))
        changes = {n: getattr(self, n) * float(f) for n, f in zip(names, factors, strict=True)}
        return self.replace(name=f"{self.name}~{fraction:g}", **changes)

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict[str, Any]:
        """Nested mapping in the TOML layout (``None`` values omitted)."""
        out: dict[str, Any] = {s.name: getattr(self, s.name) for s in specs(type(self))
                               if s.section is None}
        for section, keys in sections(type(self)).items():
            values = {k: getattr(self, k) for k in keys if getattr(self, k) is not None}
            if values:
                out[section] = values
        return out

    def save(self, path: str | Path) -> None:
        """Write the parameter set as TOML."""
        import tomli_w

        Path(path).write_text(tomli_w.dumps(self.to_dict()))

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, origin: str = "<dict>") -> HeliParams:
        """Build from the nested TOML layout; unknown keys and wrong types raise."""
        flat: dict[str, Any] = {}
        layout = sections(cls)
        top = [s.name for s in specs(cls) if s.section is None]
        for key, value in data.items():
            if key in top:
                flat[key] = value
            elif key in layout:
                if not isinstance(value, dict):
                    raise ParameterError(f"{origin}: [{key}] must be a table")
                for sub, v in value.items():
                    if sub not in layout[key]:
                        raise ParameterError(
                            f"{origin}: unknown key '{key}.{sub}' (allowed: "
                            f"{', '.join(layout[key])})")
                    flat[sub] = v
            else:
                raise ParameterError(
                    f"{origin}: unknown key '{key}' (allowed: "
                    f"{', '.join([*top, *layout])})")
        missing = [f.name for f in dataclasses.fields(cls)
                   if f.default is dataclasses.MISSING and f.name not in flat]
        if missing:
            raise ParameterError(f"{origin}: missing required field(s): {', '.join(missing)}")
        try:
            return cls(**flat)
        except ParameterError as exc:
            raise ParameterError(f"{origin}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> HeliParams:
        """Read a TOML parameter file."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8-sig"))   # a BOM: Notepad
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ParameterError(f"{path}: not valid TOML: {exc}") from None
        except OSError as exc:
            raise ParameterError(f"{path}: cannot read: {exc.strerror}") from None
        return cls.from_dict(data, origin=str(path))


HeliParams.__doc__ += field_table(HeliParams, indent="    ") + "\n"


PRESETS: dict[str, HeliParams] = {
    "paper": HeliParams(
        Jp=0.0219, Jy=0.022, Dp=0.0071, Dy=0.022,
        Kpp=0.0011, Kpy=0.0022, Kyp=-0.0027, Kyy=0.0022,
        L=0.0071, m=1.075, g=9.81,
        kappa=0.8, B1=0.2, B2=-0.25,
        name="paper",
        source="Zhao et al. 2023, section 4.1 (plant, backlash); pitch stops and rest "
               "pose from the Quanser 2-DOF Helicopter manual",
    ),
    "quanser-heli": HeliParams(
        Jp=0.0384, Jy=0.0432, Dp=0.800, Dy=0.318,
        Kpp=0.204, Kpy=0.0068, Kyp=0.0219, Kyy=0.072,
        L=0.186, m=1.3872, g=9.81,
        kappa=0.8, B1=0.2, B2=-0.25,
        v_max_pitch=24.0, v_max_yaw=15.0,
        encoder_counts_pitch=4096, encoder_counts_yaw=8192, rate_filter_rad_s=100.0,
        control_rate_hz=1000.0,
        name="quanser-heli",
        source="Quanser 2-DOF Helicopter laboratory manual, Table 2; backlash assumed "
               "equal to Zhao et al. 2023",
    ),
}


#: The thrust gains, whose matrix HeliModel checks as a whole (not field by field).
_GAINS = frozenset(("Kpp", "Kpy", "Kyp", "Kyy"))


@functools.cache
def _field_names() -> tuple[tuple[str, ...], frozenset[str]]:
    """The fields of :class:`HeliParams` (all set by its constructor), in order and as a
    set."""
    order = tuple(f.name for f in dataclasses.fields(HeliParams) if f.init)
    return order, frozenset(order)


def _physical_preset(**fields: Any) -> HeliParams:
    """A physical-structure preset whose nominal gains K are its rotors' secant gains at
    :data:`~twin.plant.rotors.NOMINAL_VOLTAGE` (derived by :meth:`HeliParams.with_nominal_gains`,
    so they have no home of their own; the identity K only passes construction)."""
    return HeliParams(structure="physical", Kpp=1.0, Kpy=0.0, Kyp=0.0, Kyy=1.0,
                      **fields).with_nominal_gains()


# The AERO's rotors: both motors are the AERO's DC motor, Kt/R = 0.042 N m/A / 8.4 ohm
# (Quanser Aero 2 user manual, Table 2.2; the original AERO uses the same motor, assumed).
_AERO_MOTOR_GAIN = 0.042 / 8.4
# Its rotor (armature and propeller) inertia, I = tau (G Ke + 2 kQ w) at w = 180 rad/s with the
# time constant tau = 0.17 s measured on AERO units (design brief 11; unit D's published
# motor model has 0.1699 s), per unit below.
_AERO_PITCH_STOP = 1.1   # rad (63 deg); assumed: Quanser publishes no AERO pitch range

PRESETS["quanser-aero"] = _physical_preset(
    # Unit F (../shared/data/aero/PROVENANCE.md): the original Quanser AERO, helicopter form.
    # Beam: pitch inertia Ibyy = 0.01837 kg m^2 about the axis (the author's formula), less
    # m h^2 and the rotors' share; the yaw inertia Ifyzz + Ibyy cos^2(theta) of the author's
    # model makes beam_izz = beam_iyy and beam_ixx ~ 0 (1e-4: a floor, assumed).
    Jp=1e-6, Jy=0.5 * 0.526 * 0.02**2, Dp=0.0031, Dy=0.0075,
    # m: the AERO body mass (Zhao et al. 4.1 = Quanser's AERO figures); h from the author's
    # identified pendulum (omega_n = 1.31 rad/s): m g h = Ibyy omega_n^2; L: a floor (the
    # AERO's beam is symmetric, its encoder zero is the hanging rest; 1e-7 m keeps the rest
    # within 0.01 of a pitch count: 1e-5 m sagged one count and a law held a limit cycle).
    m=1.075, L=1e-7, h=0.01837 * 1.31**2 / (1.075 * 9.81), g=9.81,
    beam_ixx=1e-4, beam_iyy=0.018277, beam_izz=0.018277,
    rotor_arm_pitch=0.158, rotor_arm_yaw=0.158,
    motor_gain_pitch=_AERO_MOTOR_GAIN, motor_gain_yaw=_AERO_MOTOR_GAIN,
    # Ke, kT, kQ: least squares on the unit's static thrust table (speed against voltage,
    # equilibrium pitch against speed; twin/plant/rotors.py's steady state), 4-18 V.
    motor_emf_pitch=0.0494, motor_emf_yaw=0.0492,
    rotor_inertia_pitch=5.25e-5, rotor_inertia_yaw=5.23e-5,
    thrust_pitch=1.270e-6, thrust_yaw=1.270e-6,
    drag_pitch=1.713e-7, drag_yaw=1.713e-7,
    # The AERO has no gears: the play stands for the amplifier's deadband (assumed).
    kappa=1.0, B1=0.05, B2=-0.05,
    v_max_pitch=24.0, v_max_yaw=24.0,
    pitch_min=-_AERO_PITCH_STOP, pitch_max=_AERO_PITCH_STOP, rest_pitch=0.0,
    encoder_counts_pitch=2048, encoder_counts_yaw=4096, rate_filter_rad_s=100.0,
    rotor_speed_sensor="tachometer",
    control_rate_hz=500.0, physics_substeps=2,
    name="quanser-aero",
    source="unit F's public logs and its author's identification "
           "(finnferdinand/orbital-stabilization-quanser-aero; ../shared/data/aero/"
           "PROVENANCE.md), motor from the Quanser Aero 2 manual Table 2.2; "
           "see models/README.md for each value",
)
PRESETS["quanser-aero2"] = _physical_preset(
    # Unit D (PROVENANCE.md): a Quanser AERO 2. Body mass, centre-of-mass offset, pitch and
    # yaw inertia and thrust displacement from the Quanser Aero 2 manual, Table 2.2; the motor,
    # thrust, pitch damping and Coulomb friction from the unit's published model.
    Jp=1e-6, Jy=0.5 * 0.526 * 0.02**2, Dp=0.0024, Dy=0.0075, coulomb_pitch=0.001763,
    m=1.07, L=1e-7, h=0.00242, g=9.81,
    beam_ixx=6e-4, beam_iyy=0.023109, beam_izz=0.023611,
    rotor_arm_pitch=0.167, rotor_arm_yaw=0.167,
    motor_gain_pitch=_AERO_MOTOR_GAIN, motor_gain_yaw=_AERO_MOTOR_GAIN,
    # w' = (15.2861 V - 0.0012417 w|w| - w) / 0.1699 with G = Kt/R: Ke = 1/15.2861,
    # I = 0.1699 G Ke, kQ = 0.0012417 G Ke; thrust 2 beta w|w| with beta = 3.7343e-6.
    motor_emf_pitch=1 / 15.2861, motor_emf_yaw=1 / 15.2861,
    rotor_inertia_pitch=0.1699 * _AERO_MOTOR_GAIN / 15.2861,
    rotor_inertia_yaw=0.1699 * _AERO_MOTOR_GAIN / 15.2861,
    thrust_pitch=2 * 3.7343e-6, thrust_yaw=2 * 3.7343e-6,
    drag_pitch=0.0012417 * _AERO_MOTOR_GAIN / 15.2861,
    drag_yaw=0.0012417 * _AERO_MOTOR_GAIN / 15.2861,
    kappa=1.0, B1=0.05, B2=-0.05,
    v_max_pitch=24.0, v_max_yaw=24.0,
    pitch_min=-_AERO_PITCH_STOP, pitch_max=_AERO_PITCH_STOP, rest_pitch=0.0,
    # pitch 2880 (unit D's quantum, 2 pi / 2880), yaw 4096 (Quanser's pal/products/aero2.py,
    # as twin/hal/quanser_maps.py maps the board)
    encoder_counts_pitch=2880, encoder_counts_yaw=4096, rate_filter_rad_s=100.0,
    rotor_speed_sensor="tachometer",
    control_rate_hz=500.0, physics_substeps=2,
    name="quanser-aero2",
    source="unit D's published model (dondi01/quanser_aero2_project; ../shared/data/aero/"
           "PROVENANCE.md) and the Quanser Aero 2 manual, Table 2.2; see models/README.md",
)
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def load_params(name_or_path: str | Path) -> HeliParams:
    """A preset by name, or a TOML file by path."""
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key]
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        params = HeliParams.load(path)
        from twin.plant.plausibility import ParameterWarning, implausible, unrunnable

        why = unrunnable(params)               # refused: MuJoCo cannot integrate it
        if why is not None:
            raise ParameterError(f"{path}: {why}")
        for message in implausible(params):   # warned, never refused: a rig may be odd
            warnings.warn(f"{path}: {message}", ParameterWarning, stacklevel=2)
        return params
    raise ParameterError(
        f"unknown parameter set '{key}': not a preset ({', '.join(PRESET_NAMES)}) "
        "and not a .toml file")


def resolve_params(spec: str | Path | HeliParams) -> HeliParams:
    """Accept a :class:`HeliParams`, a preset name or a TOML path."""
    return spec if isinstance(spec, HeliParams) else load_params(spec)


