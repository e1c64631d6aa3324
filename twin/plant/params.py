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

TOML layout (all keys optional except the plant; SI units, angles in rad)::

    name = "my-rig"
    source = "where the numbers come from"
    [plant]      Jp Jy Dp Dy Kpp Kpy Kyp Kyy L m g
    [backlash]   kappa B1 B2
    [limits]     v_max_pitch v_max_yaw pitch_min pitch_max
    [sensors]    encoder_counts_pitch encoder_counts_yaw rate_filter_rad_s
    [timing]     control_rate_hz physics_substeps
    [pose]       rest_pitch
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

__all__ = ["HeliParams", "ParameterError", "PRESETS", "PRESET_NAMES", "load_params",
           "resolve_params"]


class ParameterError(ValueError):
    """A parameter set breaks a rule; the message names the field and the rule."""


@dataclass(frozen=True)
class HeliParams:
    """Complete parameter set of one rig.

    =====================  ==============================================  =========
    field                  meaning                                          unit
    =====================  ==============================================  =========
    Jp, Jy                 moment of inertia about pitch / yaw axis         kg m^2
    Dp, Dy                 viscous friction about pitch / yaw               N m s/rad
    Kpp, Kpy               torque of Vp / Vy on pitch                       N m/V
    Kyp, Kyy               torque of Vp / Vy on yaw                         N m/V
    L                      centre-of-mass distance from the pivot           m
    m                      moving mass                                      kg
    g                      gravitational acceleration                       m/s^2
    kappa                  backlash slope, eq. (1)                          1
    B1, B2                 backlash offsets (B1 > 0 > B2), eq. (1)          V
    v_max_pitch/_yaw       amplifier voltage limit, ``None`` = unlimited    V
    pitch_min, pitch_max   mechanical pitch stops                           rad
    encoder_counts_*       encoder resolution, ``None`` = exact             counts/rev
    rate_filter_rad_s      cutoff of the encoder-rate filter w s/(s+w)      rad/s
    control_rate_hz        control (and sensor) rate                        Hz
    physics_substeps       MuJoCo steps per control period                  1
    rest_pitch             pitch angle resting on the lower stop            rad
    =====================  ==============================================  =========
    """

    Jp: float
    Jy: float
    Dp: float
    Dy: float
    Kpp: float
    Kpy: float
    Kyp: float
    Kyy: float
    L: float
    m: float
    g: float = 9.81
    kappa: float = 0.8
    B1: float = 0.2
    B2: float = -0.25
    v_max_pitch: float | None = None
    v_max_yaw: float | None = None
    pitch_min: float = -math.radians(40.5)
    pitch_max: float = math.radians(40.5)
    encoder_counts_pitch: int | None = None
    encoder_counts_yaw: int | None = None
    rate_filter_rad_s: float | None = None
    control_rate_hz: float = 1000.0
    physics_substeps: int = 1
    rest_pitch: float = -math.radians(40.5)
    name: str = "custom"
    source: str = ""

    def __post_init__(self) -> None:
        _validate(self)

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
                            for f in dataclasses.fields(HeliModel)})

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
        names = ("Jp", "Jy", "Dp", "Dy", "Kpp", "Kpy", "Kyp", "Kyy", "L", "m")
        factors = rng.uniform(1.0 - fraction, 1.0 + fraction, size=len(names))
        changes = {n: getattr(self, n) * float(f) for n, f in zip(names, factors, strict=True)}
        return self.replace(name=f"{self.name}~{fraction:g}", **changes)

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict[str, Any]:
        """Nested mapping in the TOML layout (``None`` values omitted)."""
        out: dict[str, Any] = {"name": self.name, "source": self.source}
        for section, keys in _SECTIONS.items():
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
        for key, value in data.items():
            if key in ("name", "source"):
                flat[key] = value
            elif key in _SECTIONS:
                if not isinstance(value, dict):
                    raise ParameterError(f"{origin}: [{key}] must be a table")
                for sub, v in value.items():
                    if sub not in _SECTIONS[key]:
                        raise ParameterError(
                            f"{origin}: unknown key '{key}.{sub}' (allowed: "
                            f"{', '.join(_SECTIONS[key])})")
                    flat[sub] = v
            else:
                raise ParameterError(
                    f"{origin}: unknown key '{key}' (allowed: name, source, "
                    f"{', '.join(_SECTIONS)})")
        missing = [f.name for f in dataclasses.fields(cls)
                   if f.default is dataclasses.MISSING and f.name not in flat]
        if missing:
            raise ParameterError(f"{origin}: missing required field(s): {', '.join(missing)}")
        _check_types(flat, origin)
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


_SECTIONS: dict[str, tuple[str, ...]] = {
    "plant": ("Jp", "Jy", "Dp", "Dy", "Kpp", "Kpy", "Kyp", "Kyy", "L", "m", "g"),
    "backlash": ("kappa", "B1", "B2"),
    "limits": ("v_max_pitch", "v_max_yaw", "pitch_min", "pitch_max"),
    "sensors": ("encoder_counts_pitch", "encoder_counts_yaw", "rate_filter_rad_s"),
    "timing": ("control_rate_hz", "physics_substeps"),
    "pose": ("rest_pitch",),
}
_INT_FIELDS = {"encoder_counts_pitch", "encoder_counts_yaw", "physics_substeps"}
_STR_FIELDS = {"name", "source"}


def _check_types(flat: dict[str, Any], origin: str) -> None:
    for key, value in flat.items():
        if key in _STR_FIELDS:
            ok = isinstance(value, str)
            want = "a string"
        elif key in _INT_FIELDS:
            ok = isinstance(value, int) and not isinstance(value, bool)
            want = "an integer"
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            want = "a number"
        if not ok:
            raise ParameterError(
                f"{origin}: field '{key}' must be {want}, got {type(value).__name__} {value!r}")


def _validate(p: HeliParams) -> None:
    """Raise :class:`ParameterError` naming the first field that breaks a rule."""
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name in _STR_FIELDS or v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"field '{f.name}' must be a number, got {v!r}")
        if not math.isfinite(v):
            raise ParameterError(f"field '{f.name}' must be finite, got {v!r}")
    rules: list[tuple[str, bool, str]] = [
        ("Jp", p.Jp > 0, "must be > 0"),
        ("Jy", p.Jy > 0, "must be > 0"),
        ("m", p.m > 0, "must be > 0"),
        ("L", p.L > 0, "must be > 0"),
        ("Dp", p.Dp >= 0, "must be >= 0"),
        ("Dy", p.Dy >= 0, "must be >= 0"),
        ("g", p.g >= 0, "must be >= 0"),
        ("kappa", p.kappa > 0, "must be > 0 (eq. 1)"),
        ("B1", p.B1 > 0, "must be > 0 (eq. 1)"),
        ("B2", p.B2 < 0, "must be < 0 (eq. 1)"),
        ("v_max_pitch", p.v_max_pitch is None or p.v_max_pitch > 0, "must be > 0"),
        ("v_max_yaw", p.v_max_yaw is None or p.v_max_yaw > 0, "must be > 0"),
        ("pitch_max", p.pitch_max > p.pitch_min, "must be > pitch_min"),
        ("pitch_min", -math.pi / 2 < p.pitch_min, "must be > -pi/2"),
        ("pitch_max", p.pitch_max < math.pi / 2, "must be < pi/2"),
        ("rest_pitch", p.pitch_min <= p.rest_pitch <= p.pitch_max,
         "must lie within [pitch_min, pitch_max]"),
        ("encoder_counts_pitch", p.encoder_counts_pitch is None or p.encoder_counts_pitch > 0,
         "must be > 0"),
        ("encoder_counts_yaw", p.encoder_counts_yaw is None or p.encoder_counts_yaw > 0,
         "must be > 0"),
        ("rate_filter_rad_s", p.rate_filter_rad_s is None or p.rate_filter_rad_s > 0,
         "must be > 0"),
        ("control_rate_hz", p.control_rate_hz > 0, "must be > 0"),
        ("physics_substeps", isinstance(p.physics_substeps, int) and p.physics_substeps >= 1,
         "must be an integer >= 1"),
    ]
    for name, ok, rule in rules:
        if not ok:
            raise ParameterError(f"field '{name}' {rule}, got {getattr(p, name)!r}")
    if abs(p.Kpp * p.Kyy - p.Kpy * p.Kyp) < 1e-15:
        raise ParameterError("fields 'Kpp, Kpy, Kyp, Kyy': the thrust-gain matrix is singular")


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


