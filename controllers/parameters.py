"""Physical parameters declared once: a dataclass field carries its unit, meaning and rule.

A parameter class declares each field with :func:`param`. Everything else is derived from
that one declaration by the functions below: validation with errors that name the field
and the rule (:func:`check_fields`), the sections of a parameter file
(:func:`sections`), the list of uncertain plant constants (:func:`uncertain_fields`) and
the table in the class docstring (:func:`field_table`). This module is pure Python so that
the controller side (:class:`controllers.model.HeliModel`) and the twin side
(``twin.plant.params.HeliParams``, which extends it) share it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
import typing
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

__all__ = ["ParameterError", "Rule", "ParamSpec", "param", "specs", "check_fields",
           "sections", "uncertain_fields", "field_table"]


class ParameterError(ValueError):
    """A parameter set breaks a rule; the message names the field and the rule."""


_OPS: dict[str, Callable[[float, float], bool]] = {
    ">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}


@dataclass(frozen=True)
class Rule:
    """A bound on a value: ``value <op> bound``.

    Parameters
    ----------
    op
        One of ``>``, ``>=``, ``<``, ``<=``.
    bound
        The bound, in the field's unit.
    label
        How the bound is written in messages (default: ``f"{bound:g}"``), e.g. ``"pi/2"``.
    """

    op: str
    bound: float
    label: str = ""

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise ValueError(f"rule operator {self.op!r} is not one of {', '.join(_OPS)}")

    def holds(self, value: float) -> bool:
        """Whether ``value`` keeps the rule."""
        return _OPS[self.op](value, self.bound)

    def __str__(self) -> str:
        return f"{self.op} {self.label or f'{self.bound:g}'}"


@dataclass(frozen=True)
class ParamSpec:
    """The metadata of one parameter field (see :func:`param`)."""

    name: str
    kind: type          #: float, int or str (from the annotation)
    optional: bool      #: ``None`` is allowed (meaning "absent": no limit, exact sensor)
    section: str | None
    unit: str
    doc: str
    rule: Rule | None
    ref: str
    uncertain: bool


def param(*, unit: str, doc: str, section: str | None, rule: Rule | None = None,
          ref: str = "", uncertain: bool = False, default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field that declares a physical parameter.

    Parameters
    ----------
    unit
        SI unit (``"1"`` for dimensionless, ``""`` for text).
    doc
        What the parameter is, one line.
    section
        Table of the parameter file the field lives in (``None``: top level).
    rule
        Bound the value must keep (checked by :func:`check_fields`).
    ref
        Where the symbol is defined, e.g. ``"eq. 4"`` (appended to rule messages).
    uncertain
        A plant constant that a nominal model may get wrong (eq. 12: F + dF, M + dM);
        perturbed by ``HeliParams.perturbed``.
    default
        Default value; without one the field is required.
    """
    meta = {"unit": unit, "doc": doc, "section": section, "rule": rule, "ref": ref,
            "uncertain": uncertain}
    return dataclasses.field(default=default, metadata=meta)


@functools.cache
def specs(cls: type) -> tuple[ParamSpec, ...]:
    """The :class:`ParamSpec` of every field of ``cls`` declared with :func:`param`."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if "unit" not in f.metadata:
            continue
        args = typing.get_args(hints[f.name]) or (hints[f.name],)
        kinds = [a for a in args if a is not type(None)]
        kind = int if int in kinds else str if str in kinds else float
        out.append(ParamSpec(name=f.name, kind=kind, optional=type(None) in args,
                             **{k: f.metadata[k] for k in
                                ("section", "unit", "doc", "rule", "ref", "uncertain")}))
    return tuple(out)


def check_fields(obj: Any, names: Collection[str] | None = None) -> None:
    """Check type, finiteness and rule of every parameter field of ``obj``.

    Parameters
    ----------
    obj
        The parameter set.
    names
        Check only these fields (in declaration order); None: every field.

    Raises
    ------
    ParameterError
        Naming the first field that breaks a rule, e.g.
        ``field 'kappa' must be > 0 (eq. 1), got 0.0``.
    """
    for s in specs(type(obj)):
        if names is not None and s.name not in names:
            continue
        v = getattr(obj, s.name)
        if v is None:
            if s.optional:
                continue
            raise ParameterError(f"field '{s.name}' must be given, got None")
        if s.kind is str:
            if not isinstance(v, str):
                raise ParameterError(
                    f"field '{s.name}' must be a string, got {type(v).__name__} {v!r}")
            continue
        if s.kind is int:
            ok, want = isinstance(v, int) and not isinstance(v, bool), "an integer"
        else:
            ok, want = isinstance(v, (int, float)) and not isinstance(v, bool), "a number"
        if not ok:
            raise ParameterError(
                f"field '{s.name}' must be {want}, got {type(v).__name__} {v!r}")
        if not math.isfinite(v):
            raise ParameterError(f"field '{s.name}' must be finite, got {v!r}")
        if s.rule is not None and not s.rule.holds(v):
            where = f" ({s.ref})" if s.ref else ""
            raise ParameterError(f"field '{s.name}' must be {s.rule}{where}, got {v!r}")


def sections(cls: type) -> dict[str, tuple[str, ...]]:
    """Field names per section of the parameter file, in declaration order."""
    out: dict[str, list[str]] = {}
    for s in specs(cls):
        if s.section is not None:
            out.setdefault(s.section, []).append(s.name)
    return {k: tuple(v) for k, v in out.items()}


def uncertain_fields(cls: type) -> tuple[str, ...]:
    """Names of the plant constants a nominal model may get wrong."""
    return tuple(s.name for s in specs(cls) if s.uncertain)


def field_table(cls: type, indent: str = "") -> str:
    """The parameter table of ``cls`` as reStructuredText, each line prefixed by ``indent``.

    Classes append it to their docstring, so that ``help(cls)`` shows every field.
    """
    rows = [("field", "section", "unit", "rule", "meaning")]
    for s in specs(cls):
        rule = "" if s.rule is None else str(s.rule)
        if s.optional:
            rule = f"{rule}, or none" if rule else "or none"
        doc = f"{s.doc} ({s.ref})" if s.ref else s.doc
        rows.append((s.name, s.section or "(top)", s.unit or "-", rule or "-", doc))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    rule_line = "  ".join("=" * w for w in widths)

    def line(r: tuple[str, ...]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()

    lines = [rule_line, line(rows[0]), rule_line, *map(line, rows[1:]), rule_line]
    return "\n".join(indent + ln for ln in lines)
