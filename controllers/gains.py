"""Gains of a control law as a checked dataclass: one declaration, every way in.

Each law declares its gains once, as a frozen dataclass whose fields carry a *kind* in
their metadata (:func:`gain`). The same checks then serve the constructor keywords, a
``--gain KEY=VALUE`` on the command line, a ``--gains FILE.toml`` and the settings a
recording stored (JSON): an unknown key, a value of the wrong type or shape, or one out of
range raises :class:`GainError`, whose message names the key and where it came from.

Kinds
-----
``"float"``     a real number (an int is accepted; a bool is not)
``"int"``       an integer
``"bool"``      true or false
``"choice"``    one of the strings in ``choices``
``"pair"``      per-axis ``[pitch, yaw]``: a number (both axes), two numbers, or a diagonal
                2x2; stored as a float array of shape (2,)
``"weight"``    a diagonal (``n`` numbers) or full ``n x n`` weight matrix; stored (n, n)
``"vector"``    exactly ``n`` numbers; stored as a float array of shape (n,)

``optional=True`` also allows ``None`` (the law then derives the value; the string
``"none"`` means ``None`` on the command line, where TOML has no null). ``positive=True``
requires every entry > 0, ``nonnegative=True`` >= 0; numbers must be finite unless
``allow_inf=True`` (``+inf``, e.g. no voltage limit).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np

from controllers.base import as_pair, json_ready

__all__ = ["GainError", "Gains", "gain", "parse_assignment", "load_gains_file"]

_KINDS = ("float", "int", "bool", "choice", "pair", "weight", "vector")


class GainError(ValueError):
    """A gain that its law's gains dataclass rejects; the message names key and source."""


def gain(default: Any, kind: str, *, unit: str = "", doc: str = "",
         choices: tuple[str, ...] = (), n: int = 0, optional: bool = False,
         positive: bool = False, nonnegative: bool = False, allow_inf: bool = False) -> Any:
    """A dataclass field of a :class:`Gains` subclass (see the module docstring).

    Parameters
    ----------
    default
        Default value (immutable: tuples, not lists or arrays).
    kind
        One of the kinds of the module docstring.
    unit, doc
        Unit and one-line meaning (for help texts and docs).
    choices
        The allowed strings of a ``"choice"``.
    n
        Size of a ``"weight"`` or ``"vector"``.
    optional, positive, nonnegative, allow_inf
        ``None`` allowed; every entry > 0; every entry >= 0; ``+inf`` allowed (no limit).
    """
    if kind not in _KINDS:
        raise ValueError(f"unknown gain kind {kind!r}")
    meta = {"kind": kind, "unit": unit, "doc": doc, "choices": tuple(choices), "n": int(n),
            "optional": optional, "positive": positive, "nonnegative": nonnegative,
            "allow_inf": allow_inf}
    return dataclasses.field(default=default, metadata=meta)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _check_value(name: str, meta: Mapping[str, Any], value: Any) -> Any:
    """``value`` normalised for its kind; ``ValueError`` naming the problem otherwise."""
    kind = meta["kind"]
    if value is None or (meta["optional"] and isinstance(value, str)
                         and value.lower() == "none"):
        if meta["optional"]:
            return None
        raise ValueError(f"{name} must be given (it has no derived default)")
    if kind == "choice":
        if not isinstance(value, str) or value not in meta["choices"]:
            raise ValueError(f"{name} must be one of {', '.join(map(repr, meta['choices']))}, "
                             f"got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return bool(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        arr = np.asarray(int(value))
    elif kind == "float":
        if not _is_number(value):
            raise ValueError(f"{name} must be a number, got {value!r}")
        arr = np.asarray(float(value))
    else:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numbers, got {value!r}") from None
        if arr.dtype == object or _has_bool(value):
            raise ValueError(f"{name} must be numbers, got {value!r}")
        if kind == "pair":
            arr = as_pair(arr, name)
        elif kind == "vector":
            if arr.shape != (meta["n"],):
                raise ValueError(f"{name} must have shape ({meta['n']},), got {arr.shape}")
        else:  # weight
            n = meta["n"]
            if arr.shape == (n,):
                arr = np.diag(arr)
            if arr.shape != (n, n):
                raise ValueError(f"{name} must have shape ({n},) or ({n}, {n}), got "
                                 f"{arr.shape}")
    if not np.all(np.isfinite(arr) | (meta["allow_inf"] & (arr == np.inf))):
        raise ValueError(f"{name} must be finite, got {json_ready(arr)}")
    if meta["positive"] and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0, got {json_ready(arr)}")
    if meta["nonnegative"] and np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0, got {json_ready(arr)}")
    if kind in ("int", "float"):
        return arr.item()
    arr.flags.writeable = False
    return arr


def _no_inf(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return None
    if isinstance(value, list):
        return [_no_inf(v) for v in value]
    return value


def _has_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return False


@dataclass(frozen=True)
class Gains:
    """Base of every law's gains dataclass: checks in ``__post_init__``, parsing, JSON.

    Subclasses are ``@dataclass(frozen=True)`` with fields made by :func:`gain`. Their own
    ``__post_init__`` (for rules across fields) must call ``super().__post_init__()`` first.
    A law that declares a gains dataclass holds its gains, an instance of it, as ``gains``.
    """

    #: A law declares this dataclass (False only for the stand-in of a plugin law that
    #: declares none: :func:`controllers.plugins.load_plugin`).
    declared: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_value(f.name, f.metadata,
                                                          getattr(self, f.name)))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The gain keys, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str,
                     base: Mapping[str, Any] | None = None, law: str | None = None) -> Self:
        """Gains from ``base`` (keywords) updated by ``data``, checked.

        Parameters
        ----------
        data
            Key -> value (TOML, JSON or parsed ``--gain`` values).
        source
            Where ``data`` came from, for messages (a file name, ``--gain``, a recording).
        base
            Keywords applied first (e.g. a named gain set); the defaults fill the rest.
        law
            The law's name for messages (default: the class name).

        Raises
        ------
        GainError
            Unknown key, or a value of the wrong type, shape or range.
        """
        keys = cls.field_names()
        for key in data:
            if key not in keys:
                raise GainError(f"{source}: {law or cls.__name__} has no gain '{key}' (its "
                                f"gains: {', '.join(keys)})")
        merged = {**(base or {}), **data}
        try:
            return cls(**merged)
        except (TypeError, ValueError) as exc:
            raise GainError(f"{source}: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of every gain (what :meth:`from_mapping` reads back).

        An infinite entry (no limit) is written as ``None``, which strict JSON can hold.
        """
        return {k: _no_inf(v) for k, v in json_ready(
            {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}).items()}

    def changed(self) -> dict[str, Any]:
        """The gains that differ from the defaults (JSON-ready)."""
        default = type(self)().as_dict()
        return {k: v for k, v in self.as_dict().items() if default[k] != v}

    @classmethod
    def describe_fields(cls) -> Iterable[tuple[str, str, str, Any]]:
        """``(key, unit, meaning, default)`` per gain (help texts, docs)."""
        for f in dataclasses.fields(cls):
            yield f.name, f.metadata.get("unit", ""), f.metadata.get("doc", ""), f.default


def parse_assignment(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--gain`` as ``(key, value)``.

    ``VALUE`` is read as a TOML value (``3``, ``0.5``, ``true``, ``[40, 7.07]``, ``"raw"``);
    a comma list without brackets is an array (``40,7.07``); anything else is a string
    (``as_printed``).

    Raises
    ------
    GainError
        No ``=``, or an empty key.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise GainError(f"--gain {text!r}: expected KEY=VALUE")
    raw = raw.strip()
    for candidate in (raw, f"[{raw}]" if "," in raw else None):
        if candidate is None:
            continue
        try:
            return key, tomllib.loads(f"v = {candidate}")["v"]
        except tomllib.TOMLDecodeError:
            pass
    return key, raw


def load_gains_file(path: Path) -> dict[str, Any]:
    """The gain table of a ``--gains FILE.toml``: top-level ``key = value`` pairs.

    Raises
    ------
    GainError
        Unreadable file, bad TOML, or a nested table.
    """
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8-sig"))   # a BOM: Notepad
    except OSError as exc:
        raise GainError(f"{path}: cannot read gains file: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GainError(f"{path}: not valid TOML: {exc}") from None
    for key, value in data.items():
        if isinstance(value, dict):
            raise GainError(f"{path}: '{key}' is a table; a gains file holds top-level "
                            "key = value pairs only")
    return data
