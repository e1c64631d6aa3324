"""How each Quanser rig is wired to its HIL board: channels, counts, signs, scales.

One :class:`QuanserMap` per rig, written once here with the source of every channel
number beside it. The ``quanser:`` backend (:mod:`twin.hal.quanser`) reads the rig through
it; ``heli2dof check-rig`` verifies it on the bench and writes a corrected copy as a TOML
mapping file that a URI takes (``quanser:aero@0?map=rig-map.toml``).

URIs (:func:`parse_quanser_uri`)::

    quanser:aero@0              the Quanser AERO on its own USB interface, board 0
    quanser:aero2@0             the Quanser AERO 2
    quanser:heli@q8_usb:0       the 2-DOF Helicopter on a Q8-USB through an amplifier
    quanser:BOARD_TYPE:ID       generic: every field from the options (map=, preset=, ...)

Conventions. Angles are the twin's: pitch nose-up positive, yaw positive as the twin's
(``docs/hal.md``). ``angle = sign * counts * 2 pi / counts_per_rev + rest offset``: the
encoders are zeroed at open, with the rig at its rest pose, whose angles are
``rest_pose`` (default: the preset's ``rest_pitch`` and yaw 0). Motor voltage =
``voltage_sign * amplifier_gain * DAC output``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.hal.base import RigError
from twin.plant.params import PRESETS, ParameterError, resolve_params

__all__ = ["QuanserMap", "QUANSER_MAPS", "parse_quanser_uri", "load_map", "map_to_toml",
           "LED_STATES"]

#: LED colours (R, G, B in 0..1) of the rig's state, for rigs with an RGB LED. Quanser's
#: own examples show green while running and red at shutdown or on an error
#: (Quanser_Academic_Resources pal/products/aero2.py, terminate()); armed is amber here so
#: that "motors live" is told apart from "open and safe".
LED_STATES: dict[str, tuple[float, float, float]] = {
    "open": (0.0, 1.0, 0.0),
    "armed": (1.0, 0.5, 0.0),
    "fault": (1.0, 0.0, 0.0),
}


#: the map's fields of board channel numbers
_CHANNEL_FIELDS = ("encoder_channels", "analog_channels", "enable_channels", "tach_channels",
                   "led_channels")


@dataclass(frozen=True)
class QuanserMap:
    """The wiring of one rig to its HIL board.

    Attributes
    ----------
    name
        Short name used in URIs (``aero``, ``aero2``, ``heli``) or ``custom``.
    board_type
        The HIL driver name (``quanser_aero_usb``, ``quanser_aero2_usb``, ``q8_usb`` ...).
    preset
        The parameter preset (or TOML file) of the rig's plant: its limits, rest pose, rate.
    encoder_channels
        Encoder input channels [pitch, yaw].
    counts_per_rev
        Encoder counts per revolution in quadrature [pitch, yaw].
    encoder_signs
        +1 or -1 [pitch, yaw]: the sign that turns counts into the twin's angles.
    analog_channels
        Analog output channels driving [pitch (main) motor, yaw (tail) motor].
    amplifier_gain
        Motor volts per DAC volt [pitch, yaw] (1 where the board drives the motors itself).
    voltage_signs
        +1 or -1 [pitch, yaw]: motor polarity.
    dac_limit
        The analog outputs' range, +/- V.
    enable_channels
        Digital outputs that enable the motor drivers (empty: none).
    enable_expiry
        What the hardware watchdog sets the enables to: ``low`` or ``tristate`` (the Q8
        series needs tristate digital outputs for its 0 V analog expiry, per the HIL
        watchdog documentation).
    tach_channels
        "Other" input channels of the rotor tachometers [main, tail] (empty: none).
    tach_counts_per_rev
        Counts per revolution of the motor encoders behind the tachometers.
    led_channels
        "Other" output channels of the RGB LED (empty: none).
    rest_pose
        [pitch, yaw] at open, rad; None: the preset's ``rest_pitch`` and 0.
    source
        Where the numbers come from.
    """

    name: str
    board_type: str
    preset: str
    encoder_channels: tuple[int, int]
    counts_per_rev: tuple[int, int]
    encoder_signs: tuple[int, int] = (1, 1)
    analog_channels: tuple[int, int] = (0, 1)
    amplifier_gain: tuple[float, float] = (1.0, 1.0)
    voltage_signs: tuple[int, int] = (1, 1)
    dac_limit: float = 10.0
    enable_channels: tuple[int, ...] = ()
    enable_expiry: str = "low"
    tach_channels: tuple[int, ...] = ()
    tach_counts_per_rev: int = 2048
    led_channels: tuple[int, ...] = ()
    rest_pose: tuple[float, float] | None = None
    source: str = ""
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("encoder_channels", "counts_per_rev", "encoder_signs",
                     "analog_channels", "amplifier_gain", "voltage_signs"):
            value = getattr(self, name)
            if len(value) != 2:
                raise RigError(f"quanser map {self.name!r}: {name} needs 2 values "
                               f"[pitch, yaw], got {list(value)}")
        for name in _CHANNEL_FIELDS:   # a board's channel numbers are uint32
            chans = getattr(self, name)
            if any(type(c) is not int or not 0 <= c < 1 << 32 for c in chans):
                raise RigError(f"quanser map {self.name!r}: {name} must be channel numbers "
                               f"(integers >= 0), got {list(chans)}")
            if len(set(chans)) != len(chans):   # (pitch and yaw on one output: each
                raise RigError(f"quanser map {self.name!r}: {name} names a channel "
                               f"twice, {list(chans)}")   # motor the other's voltage)
        for name in ("encoder_signs", "voltage_signs"):
            if any(s not in (1, -1) for s in getattr(self, name)):
                raise RigError(f"quanser map {self.name!r}: {name} must be +1 or -1, got "
                               f"{list(getattr(self, name))}")
        if any(n <= 0 for n in self.counts_per_rev) or self.tach_counts_per_rev <= 0:
            raise RigError(f"quanser map {self.name!r}: counts per revolution must be > 0")
        if any(type(n) is not int for n in (*self.counts_per_rev, self.tach_counts_per_rev)):
            raise RigError(f"quanser map {self.name!r}: counts per revolution must be "
                           f"integers, got {list(self.counts_per_rev)}, "
                           f"{self.tach_counts_per_rev!r}")
        if self.rest_pose is not None and not (
                len(self.rest_pose) == 2 and all(type(v) in (int, float) and math.isfinite(v)
                                                 and abs(v) <= 2.0 * math.pi
                                                 for v in self.rest_pose)):
            raise RigError(f"quanser map {self.name!r}: rest_pose must be [pitch, yaw], "
                           f"two finite angles within +-2 pi rad, got {list(self.rest_pose)}")
        if any(not (math.isfinite(g) and g > 0) for g in self.amplifier_gain):
            raise RigError(f"quanser map {self.name!r}: amplifier_gain must be finite and "
                           f"> 0, got {list(self.amplifier_gain)}")
        if not (math.isfinite(self.dac_limit) and self.dac_limit > 0):
            raise RigError(f"quanser map {self.name!r}: dac_limit must be > 0")
        if self.enable_expiry not in ("low", "tristate"):
            raise RigError(f"quanser map {self.name!r}: enable_expiry must be 'low' or "
                           f"'tristate', got {self.enable_expiry!r}")
        if self.tach_channels and len(self.tach_channels) != 2:
            raise RigError(f"quanser map {self.name!r}: tach_channels needs 2 values")

    @property
    def quanta(self) -> tuple[float, float]:
        """Angle per count [pitch, yaw], rad."""
        return (2.0 * math.pi / self.counts_per_rev[0], 2.0 * math.pi / self.counts_per_rev[1])

    def replace(self, **changes: Any) -> QuanserMap:
        """A copy with ``changes`` applied (and checked)."""
        return dataclasses.replace(self, **changes)


#: The AERO's plant preset; until the physical-structure preset lands, the heli's stands in
#: (its limits and stops, not the AERO's physics: a placeholder named in the map's notes).
_AERO_PRESET = "quanser-aero" if "quanser-aero" in PRESETS else "quanser-heli"

#: The rigs this project knows, each with the source of its channel numbers.
QUANSER_MAPS: dict[str, QuanserMap] = {
    # Quanser AERO (first generation), its own USB interface.
    "aero": QuanserMap(
        name="aero",
        board_type="quanser_aero_usb",   # hil_open("quanser_aero_usb", "0"): QUARC models of
                                         # finnferdinand/orbital-stabilization-quanser-aero
        preset=_AERO_PRESET,
        encoder_channels=(2, 3),         # pitch = encoder 2, yaw = encoder 3 (0, 1 are the
                                         # motors): BlueRiverTech/quanser-openai-driver
                                         # QuanserAero, encoder_r_channels [0, 1, 2, 3]
        counts_per_rev=(2048, 4096),     # ../shared/data/aero/PROVENANCE.md, unit F
        encoder_signs=(1, 1),            # unconfirmed: heli2dof check-rig confirms
        analog_channels=(0, 1),          # AO 0 = front (main) rotor, AO 1 = back (tail):
                                         # PROVENANCE.md unit F, analog_w_channels [0, 1]
        amplifier_gain=(1.0, 1.0),       # write_analog takes motor volts (built-in drivers)
        dac_limit=24.0,                  # "amplifier limited to +-24 V": PROVENANCE.md unit F
        enable_channels=(0, 1),          # digital_w_channels [0, 1]: quanser-openai-driver
        enable_expiry="low",
        tach_channels=(14000, 14001),    # other_r 14000, 14001 = motor 0, 1 speed, counts/s:
                                         # quanser-openai-driver; pal/products/aero2.py
        tach_counts_per_rev=2048,        # motorSpeed = 2 pi other / 2048: pal aero2.py
        led_channels=(11000, 11001, 11002),  # led_w_channels (RGB): quanser-openai-driver
        rest_pose=(0.0, 0.0),            # encoders zeroed where the beam hangs (unit F)
        source="BlueRiverTech/quanser-openai-driver (QuanserAero channels); "
               "quanser/Quanser_Academic_Resources pal/products/aero2.py (scales); "
               "../shared/data/aero/PROVENANCE.md unit F (rotors, counts, +-24 V)",
        notes=("encoder signs unconfirmed on hardware",),
    ),
    # Quanser AERO 2, its own USB interface.
    "aero2": QuanserMap(
        name="aero2",
        board_type="quanser_aero2_usb",  # card.open("quanser_aero2_usb", id): pal aero2.py
        preset="quanser-aero2" if "quanser-aero2" in PRESETS else _AERO_PRESET,
        encoder_channels=(2, 3),         # pitchAngle = encoder 2, yawAngle = encoder 3: pal
                                         # aero2.py read_analog_encoder_other_channels
        counts_per_rev=(2880, 4096),     # 2 pi enc[2] / 2880, 2 pi enc[3] / 4096: pal aero2.py
        encoder_signs=(-1, 1),           # pitch = -raw for positive pitch on positive
                                         # voltage: PROVENANCE.md unit D; yaw unconfirmed
        analog_channels=(0, 1),          # WRITE_ANALOG_CHANNELS [0, 1]: pal aero2.py
        amplifier_gain=(1.0, 1.0),
        dac_limit=15.0,                  # write_voltage clips to +-15 V: pal aero2.py
        enable_channels=(0, 1),          # WRITE_DIGITAL_CHANNELS [0, 1]: pal aero2.py
        enable_expiry="low",
        tach_channels=(14000, 14001),    # motorSpeed from other 14000, 14001: pal aero2.py
        tach_counts_per_rev=2048,        # 2 pi other / 2048: pal aero2.py
        led_channels=(11000, 11001, 11002),  # WRITE_OTHER_CHANNELS (RGB): pal aero2.py
        rest_pose=(0.0, 0.0),
        source="quanser/Quanser_Academic_Resources 0_libraries/python/pal/products/aero2.py; "
               "../shared/data/aero/PROVENANCE.md unit D (pitch sign)",
        notes=("yaw encoder sign unconfirmed on hardware",),
    ),
    # Quanser 2-DOF Helicopter on a Q8-USB, motors through a linear amplifier.
    "heli": QuanserMap(
        name="heli",
        board_type="q8_usb",             # QUARC driver name q8_usb: docs.quanser.com Q8-USB
        preset="quanser-heli",
        encoder_channels=(0, 1),         # pitch on encoder 0, yaw on encoder 1: the usual
                                         # wiring; unconfirmed (check-rig confirms)
        counts_per_rev=(4096, 8192),     # design brief section 5 (the manual's Table 2)
        encoder_signs=(1, 1),            # unconfirmed: heli2dof check-rig confirms
        analog_channels=(0, 1),          # AO 0 -> pitch (front) motor amplifier, AO 1 -> yaw
        amplifier_gain=(3.0, 3.0),       # ASSUMED 3 V/V (a VoltPAQ at its usual setting);
                                         # state yours: ?gain=G or a map file
        dac_limit=10.0,                  # Q8-USB analog outputs +-10 V: docs.quanser.com
        enable_channels=(),              # the amplifier has no enable line on the board
        enable_expiry="tristate",        # Q8 series: 0 V expiry needs tristate digitals
                                         # (HIL watchdog_set_analog_expiration_state docs)
        tach_channels=(),                # no tachometers
        led_channels=(),
        rest_pose=None,                  # the preset's rest pitch (-40.5 deg, on its stop)
        source="quanser-heli preset (counts, limits, rest pose); Q8-USB HIL documentation "
               "(board, DAC range, watchdog); channel numbers and amplifier gain assumed",
        notes=("channels, signs and the amplifier gain are assumptions: run check-rig",),
    ),
}

_MAP_KEYS = {f.name for f in dataclasses.fields(QuanserMap)}


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip() != "")


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(",") if v.strip() != "")


def _pair(values: tuple[Any, ...]) -> tuple[Any, Any]:
    return (values[0], values[0]) if len(values) == 1 else tuple(values)  # type: ignore


#: URI options of ``quanser:`` (name -> (parser, help)); each overrides the map's field.
URI_OPTIONS: dict[str, tuple[Any, str]] = {
    "map": (str, "mapping file (TOML) written by heli2dof check-rig"),
    "preset": (str, "parameter preset or TOML of the rig's plant"),
    "gain": (_floats, "amplifier gain, motor V per DAC V (one value or pitch,yaw)"),
    "encoders": (_ints, "encoder channels pitch,yaw"),
    "counts": (_ints, "encoder counts/rev pitch,yaw"),
    "signs": (_ints, "encoder signs pitch,yaw (+1 or -1)"),
    "analog": (_ints, "analog output channels pitch,yaw"),
    "enable": (_ints, "motor-enable digital outputs (comma list; empty: none)"),
    "tach": (_ints, "tachometer other-input channels main,tail (empty: none)"),
    "watchdog_ms": (float, "hardware watchdog timeout, ms (default 100)"),
}
_OPTION_FIELD = {"gain": "amplifier_gain", "encoders": "encoder_channels",
                 "counts": "counts_per_rev", "signs": "encoder_signs",
                 "analog": "analog_channels", "enable": "enable_channels",
                 "tach": "tach_channels"}
_PAIRS = {"amplifier_gain", "encoder_channels", "counts_per_rev", "encoder_signs",
          "analog_channels"}


def load_map(path: str | Path, base: QuanserMap | None = None) -> QuanserMap:
    """Read a mapping file (its ``[quanser]`` table) over ``base``.

    Raises
    ------
    RigError
        The file is missing, not TOML, or has unknown keys or bad values (named).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))   # a BOM: Notepad
    except OSError as exc:
        raise RigError(f"quanser map file {path}: cannot read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RigError(f"quanser map file {path}: not valid TOML: {exc}") from None
    table = data.get("quanser")
    if not isinstance(table, dict):
        raise RigError(f"quanser map file {path}: no [quanser] table")
    unknown = sorted(set(table) - _MAP_KEYS)
    if unknown:
        raise RigError(f"quanser map file {path}: unknown key(s) {', '.join(unknown)} "
                       f"(allowed: {', '.join(sorted(_MAP_KEYS))})")
    changes = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}
    try:
        if base is None:
            return QuanserMap(**{"name": "custom", **changes})
        return base.replace(**changes)
    except (TypeError, ValueError) as exc:
        raise RigError(f"quanser map file {path}: {exc}") from None
    except RigError as exc:
        raise RigError(f"quanser map file {path}: {exc}") from None


def map_to_toml(qmap: QuanserMap, header: str = "") -> str:
    """The ``[quanser]`` table of ``qmap`` as TOML text (what :func:`load_map` reads)."""
    import tomli_w

    values = {k: (list(v) if isinstance(v, tuple) else v)
              for k, v in dataclasses.asdict(qmap).items() if v is not None}
    text = tomli_w.dumps({"quanser": values})
    lines = [f"# {line}" for line in header.splitlines()]
    return ("\n".join(lines) + "\n\n" if lines else "") + text


def parse_quanser_uri(uri: str, options: dict[str, Any]) -> tuple[QuanserMap, str, float]:
    """``(map, board identifier, watchdog timeout s)`` of a ``quanser:`` URI (no query).

    Raises
    ------
    RigError
        Unknown rig name, a malformed URI or option; the message names the URI and the
        known forms.
    """
    body = uri[len("quanser:"):]
    known = ", ".join(f"quanser:{n}@0" for n in QUANSER_MAPS) + ", quanser:heli@q8_usb:0, " \
        "quanser:BOARD_TYPE:ID?preset=...&encoders=P,Y&counts=P,Y"
    if "@" in body:
        name, _, where = body.partition("@")
        if name not in QUANSER_MAPS:
            raise RigError(f"unknown quanser rig {name!r} in {uri!r} (known: {known})")
        qmap = QUANSER_MAPS[name]
        board, sep, ident = where.rpartition(":")
        if sep:
            if not board:
                raise RigError(f"empty board type in {uri!r} (known: {known})")
            qmap = qmap.replace(board_type=board)
        else:
            ident = where
    else:
        board, sep, ident = body.partition(":")
        if not sep or not board:
            raise RigError(f"malformed quanser URI {uri!r} (expected: {known})")
        preset = options.get("preset", "paper")
        try:
            params = resolve_params(preset)
        except ParameterError as exc:
            raise RigError(f"{uri}: preset: {exc}") from None
        counts = (params.encoder_counts_pitch or 4096, params.encoder_counts_yaw or 4096)
        qmap = QuanserMap(name="custom", board_type=board, preset=preset,
                          encoder_channels=(0, 1), counts_per_rev=counts,
                          source=f"generic URI {uri}")
    if not ident:
        raise RigError(f"no board identifier in {uri!r} (e.g. quanser:aero@0)")
    if "map" in options:
        qmap = load_map(options["map"], qmap)
    changes: dict[str, Any] = {}
    if "preset" in options:
        changes["preset"] = options["preset"]
    for opt, name in _OPTION_FIELD.items():
        if opt in options:
            value = options[opt]
            changes[name] = _pair(value) if name in _PAIRS and value else value
    if changes:
        try:
            qmap = qmap.replace(**changes)
        except RigError as exc:
            raise RigError(f"{uri}: {exc}") from None
        except (TypeError, ValueError, IndexError) as exc:
            raise RigError(f"{uri}: bad option: {exc}") from None
    watchdog_s = 0.1
    if "watchdog_ms" in options:
        ms = options["watchdog_ms"]
        if not (math.isfinite(ms) and 1.0 <= ms <= 10_000.0):
            raise RigError(f"rig URI option watchdog_ms={ms!r} in {uri!r}: must be within "
                           "[1, 10000] ms")
        watchdog_s = 1e-3 * ms
    return qmap, ident, watchdog_s
