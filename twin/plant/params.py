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
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.model import HeliModel
from controllers.parameters import (
    ParameterError,
    Rule,
    field_table,
    param,
    sections,
    specs,
    uncertain_fields,
)

__all__ = ["HeliParams", "ParameterError", "PRESETS", "PRESET_NAMES", "load_params",
           "resolve_params"]


_POS = Rule(">", 0.0)
_PITCH_STOP = math.radians(40.5)   # Quanser 2-DOF Helicopter manual: stops at +-40.5 deg


@dataclass(frozen=True, kw_only=True)
class HeliParams(HeliModel):
    """Complete parameter set of one rig: the plant model plus its limits, sensors, timing.

    The fields of :class:`~controllers.model.HeliModel` (plant, backlash) come first. All
    fields are keyword-only; construction validates them and raises
    :class:`ParameterError` naming the first field that breaks its rule. The table of
    fields:

"""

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
    encoder_counts_pitch: int | None = param(
        section="sensors", unit="counts/rev", rule=_POS, default=None,
        doc="pitch encoder resolution (none = exact)")
    encoder_counts_yaw: int | None = param(
        section="sensors", unit="counts/rev", rule=_POS, default=None,
        doc="yaw encoder resolution (none = exact)")
    rate_filter_rad_s: float | None = param(
        section="sensors", unit="rad/s", rule=_POS, default=None,
        doc="cutoff w of the encoder-rate filter w s/(s+w) (none = no filter)")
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
        relations = [
            ("pitch_max", self.pitch_max > self.pitch_min, "must be > pitch_min"),
            ("rest_pitch", self.pitch_min <= self.rest_pitch <= self.pitch_max,
             "must lie within [pitch_min, pitch_max]"),
            ("h", abs(self.h) < 1.0, "must lie within (-1, 1) m"),
        ]
        for name, ok, rule in relations:
            if not ok:
                raise ParameterError(f"field '{name}' {rule}, got {getattr(self, name)!r}")

    # ------------------------------------------------------------------ derived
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
        """The rigid-body model of eqs. (4)-(5) that these parameters define."""
        return HeliModel(**{f.name: getattr(self, f.name)
                            for f in dataclasses.fields(HeliModel)})  # a view of the plant

    def replace(self, **changes: Any) -> HeliParams:
        """A copy with ``changes`` applied and validated."""
        return dataclasses.replace(self, **changes)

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
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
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
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def load_params(name_or_path: str | Path) -> HeliParams:
    """A preset by name, or a TOML file by path."""
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key]
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        return HeliParams.load(path)
    raise ParameterError(
        f"unknown parameter set '{key}': not a preset ({', '.join(PRESET_NAMES)}) "
        "and not a .toml file")


def resolve_params(spec: str | Path | HeliParams) -> HeliParams:
    """Accept a :class:`HeliParams`, a preset name or a TOML path."""
    return spec if isinstance(spec, HeliParams) else load_params(spec)


