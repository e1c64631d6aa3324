"""References a lab measures: ``--reference NAME=VALUE[:UNCERTAINTY]``.

A reference is a parameter the lab measures by other means than the logs (the mass on a
scale, a length with a ruler, an inertia from CAD or a pendulum test). calibrate holds it
at the stated value and, in each fitted parameter's budget, moves it by its stated
uncertainty (instead of the 25 % it assumes for a preset's number) and counts how far the
fit follows.

The uncertainty is written with its unit: ``0.5%`` (of the value), ``1mm``, ``2g`` or a
bare number in the parameter's SI unit. Left out, it is the default of the parameter's kind
(:data:`DEFAULT_UNCERTAINTY`). A relative one (a stated ``%``, or a kind's default) on a
value of 0 is refused: it would be no uncertainty at all.

Every parameter of :data:`KIND` is one a lab can measure without the logs. Of the physical
structure's terms, the beam's tilt, its air drag, the rotors' reverse-thrust ratios and the
soft pitch stop are among them (their instruments: :data:`DEFAULT_UNCERTAINTY`); the stops,
the frame, ``g`` and the sensors are never fitted, so they need no reference.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from twin.calibration.numbers import finite_number

__all__ = ["DEFAULT_UNCERTAINTY", "KIND", "Reference", "parse_reference", "parse_references"]

#: The kind of each parameter a lab may state as a reference (what sets its default
#: uncertainty and the units its uncertainty may be written in).
KIND: dict[str, str] = {
    "m": "mass",
    "L": "length", "h": "length", "rotor_arm_pitch": "length", "rotor_arm_yaw": "length",
    "Jp": "inertia", "Jy": "inertia", "beam_ixx": "inertia", "beam_iyy": "inertia",
    "beam_izz": "inertia", "rotor_inertia_pitch": "inertia", "rotor_inertia_yaw": "inertia",
    "kappa": "gear", "B1": "voltage", "B2": "voltage",
    "motor_gain_pitch": "motor", "motor_gain_yaw": "motor",
    "motor_emf_pitch": "motor", "motor_emf_yaw": "motor",
    "thrust_pitch": "rotor bench", "thrust_yaw": "rotor bench",
    "drag_pitch": "rotor bench", "drag_yaw": "rotor bench",
    "Kpp": "rotor bench", "Kpy": "rotor bench", "Kyp": "rotor bench", "Kyy": "rotor bench",
    "Dp": "friction", "Dy": "friction", "coulomb_pitch": "friction", "coulomb_yaw": "friction",
    "thrust_reverse_pitch": "rotor bench", "thrust_reverse_yaw": "rotor bench",
    "beam_drag_pitch": "beam drag", "beam_drag_yaw": "beam drag",
    "beam_tilt": "tilt",
    "pitch_spring": "spring", "pitch_spring_from": "angle",
}
#: Default uncertainty of each kind: (value, unit), unit "%" (relative) or an SI unit.
#: What a lab's usual instrument gives: a kitchen or lab scale; a ruler or calliper on a
#: pivot-to-hub distance; CAD or a bifilar-pendulum test of an inertia; a gear datasheet;
#: the amplifier deadband from a slow ramp; a motor datasheet (Kt/R, Ke); a thrust-stand run
#: of a rotor (forward and reversed: the reverse-thrust ratio); a separate decay test of a
#: bearing; a decay with the rotors still whose quadratic part is the beam's air drag (a yaw
#: spin-down, or a wide free pitch swing with yaw clamped: about 30 % from one decay, less
#: from several speeds); the beam's principal axes from CAD (the tilt); a force gauge or
#: hung masses at a known arm above the soft stop, read on the encoder (the pitch spring's
#: stiffness), and the encoder or an inclinometer where it begins to act.
DEFAULT_UNCERTAINTY: dict[str, tuple[float, str]] = {
    "mass": (0.5, "%"),
    "length": (1e-3, "m"),
    "inertia": (5.0, "%"),
    "gear": (2.0, "%"),
    "voltage": (0.02, "V"),
    "motor": (5.0, "%"),
    "rotor bench": (5.0, "%"),
    "friction": (10.0, "%"),
    "beam drag": (30.0, "%"),
    "tilt": (0.02, "rad"),
    "spring": (10.0, "%"),
    "angle": (0.01, "rad"),
}
#: Units an uncertainty may be written in, per kind, with the factor to SI.
_UNITS: dict[str, dict[str, float]] = {
    "mass": {"kg": 1.0, "g": 1e-3},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "voltage": {"V": 1.0, "mV": 1e-3},
    "tilt": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0},
    "angle": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0},
}
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"


@dataclass(frozen=True)
class Reference:
    """One stated reference: ``value`` (SI) known to within ``uncertainty`` (SI, absolute)."""

    name: str
    value: float
    uncertainty: float
    stated: str          #: the uncertainty as written (or the default used)

    def describe(self) -> str:
        """``m = 1.075 ± 0.0054 (0.5 %)`` for the report."""
        return f"{self.name} = {self.value:.6g} ± {self.uncertainty:.3g} ({self.stated})"


def _uncertainty(name: str, value: float, text: str) -> float:
    kind = KIND[name]
    m = re.fullmatch(rf"\s*({_NUMBER})\s*(%|[A-Za-z]+)?\s*", text)
    if m is None:
        raise ValueError(f"--reference {name}: uncertainty {text!r} is not a number with an "
                         "optional unit (e.g. 0.5%, 1mm, 2g)")
    x, unit = float(m.group(1)), m.group(2)
    if not math.isfinite(x):    # 1e400
        raise ValueError(f"--reference {name}: uncertainty {text!r} is not finite")
    if x < 0:
        raise ValueError(f"--reference {name}: uncertainty must be >= 0, got {text!r}")
    if unit == "%":
        if value == 0.0 and x > 0.0:
            raise ValueError(_zero_relative(name, f"{x:g} %"))
        return abs(value) * x / 100.0
    if unit is None:
        return x
    units = _UNITS.get(kind, {})
    if unit not in units:
        allowed = ", ".join(["%", *units]) if units else "%, or a bare number in SI units"
        raise ValueError(f"--reference {name}: unit {unit!r} does not apply to a {kind} "
                         f"(use {allowed})")
    return x * units[unit]


def _zero_relative(name: str, what: str) -> str:
    """The refusal of a relative uncertainty on a reference of 0 (it would be none: the
    value taken as exact, without a word)."""
    return (f"--reference {name}=0: an uncertainty relative to the value ({what}) is none "
            f"at 0; state it in the parameter's SI unit ({name}=0:U), or {name}=0:0 for "
            "an exact 0")


def parse_reference(text: str) -> Reference:
    """``"L=0.186:1mm"`` -> ``Reference("L", 0.186, 0.001, "1mm")``.

    Raises
    ------
    ValueError
        On an unknown parameter, a malformed value or an uncertainty in a unit that does
        not fit the parameter's kind.
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--reference {text!r}: expected NAME=VALUE[:UNCERTAINTY] "
                         "(e.g. m=1.075:0.5%)")
    if name not in KIND:
        raise ValueError(f"--reference: {name!r} is not a parameter a lab states as a "
                         f"reference (known: {', '.join(KIND)})")
    value_text, colon, unc_text = rest.partition(":")
    if colon and not unc_text.strip():   # m=1.0: a slip, not a choice of the default
        amount, unit = DEFAULT_UNCERTAINTY[KIND[name]]
        raise ValueError(f"--reference {text!r}: no uncertainty after ':' (e.g. "
                         f"{name}={value_text.strip()}:{amount:g}{unit}; leave out ':' for "
                         f"the default of a {KIND[name]}, {amount:g} {unit})")
    try:
        value = finite_number(value_text)
    except ValueError as exc:
        raise ValueError(f"--reference {name}: value {value_text!r} {exc} (SI units: kg, m, "
                         "kg m^2, ...)") from None
    if unc_text.strip():
        return Reference(name, value, _uncertainty(name, value, unc_text), unc_text.strip())
    amount, unit = DEFAULT_UNCERTAINTY[KIND[name]]
    if unit == "%" and value == 0.0:
        raise ValueError(_zero_relative(name, f"the default of a {KIND[name]}, {amount:g} %"))
    stated = f"{amount:g}{unit if unit == '%' else ' ' + unit} (default, {KIND[name]})"
    u = abs(value) * amount / 100.0 if unit == "%" else amount
    return Reference(name, value, u, stated)


def parse_references(items: Iterable[str] | None) -> dict[str, Reference]:
    """Every ``--reference`` given, by name (a name given twice is an error)."""
    out: dict[str, Reference] = {}
    for text in items or ():
        ref = parse_reference(text)
        if ref.name in out:
            raise ValueError(f"--reference {ref.name} given twice")
        out[ref.name] = ref
    return out
