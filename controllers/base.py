"""Controller protocol, reference sample and control output shared by every law.

State convention (Zhao et al. 2023, eq. 6): ``measured_state = [theta, psi, theta_dot,
psi_dot]`` in rad and rad/s; the controller returns the *desired* input ``u_d`` in V, which
the plant passes through the backlash of eq. (1) to get the applied ``tau``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from controllers.errors import NonFiniteOutput

__all__ = ["Reference", "FloatReference", "ControlOutput", "Controller", "as_state",
           "checked_output", "as_pair", "json_ready", "DiagnosticsLayout", "PackedDiagnostics",
           "state_floats", "pair_floats", "reference_floats", "sign"]


@dataclass(frozen=True)
class Reference:
    """Desired output and its first two time derivatives at one instant.

    Attributes
    ----------
    y_d
        Desired ``[theta, psi]``, rad, shape (2,).
    yd_dot
        Its time derivative, rad/s, shape (2,).
    yd_ddot
        Its second time derivative, rad/s^2, shape (2,).
    """

    y_d: np.ndarray
    yd_dot: np.ndarray
    yd_ddot: np.ndarray

    def __init__(self, y_d: np.ndarray, yd_dot: np.ndarray, yd_ddot: np.ndarray) -> None:
        # The generated frozen __init__ with the fields stored directly: one sample is built
        # every control step, and object.__setattr__ per field costs about 0.2 us more.
        d = self.__dict__
        d["y_d"] = y_d
        d["yd_dot"] = yd_dot
        d["yd_ddot"] = yd_ddot

    @classmethod
    def constant(cls, y_d: Any) -> Reference:
        """A set-point: ``y_d`` with zero derivatives."""
        y = as_pair(y_d, "y_d")
        return cls(y, np.zeros(2), np.zeros(2))


class FloatReference(Reference):
    """A :class:`Reference` held as its six floats (a generator's per-step sample).

    :func:`reference_floats` returns them as they are; ``y_d``, ``yd_dot`` and ``yd_ddot``
    are (2,) float64 arrays made on first access (then kept: the same array on every
    access), so a step whose readers take the floats builds no array.

    Attributes
    ----------
    floats
        ``(y_d[0], y_d[1], yd_dot[0], yd_dot[1], yd_ddot[0], yd_ddot[1])``, rad, rad/s,
        rad/s^2.
    """

    def __init__(self, ydp: float, ydy: float, vdp: float, vdy: float, adp: float,
                 ady: float) -> None:
        self.__dict__["floats"] = (ydp, ydy, vdp, vdy, adp, ady)

    def _pair(self, key: str, i: int) -> np.ndarray:
        d = self.__dict__
        arr = d.get(key)
        if arr is None:
            f = d["floats"]
            arr = d[key] = np.array(f[i:i + 2])
        return arr  # type: ignore[no-any-return]

    @property  # type: ignore[override]
    def y_d(self) -> np.ndarray:
        """Desired ``[theta, psi]``, rad, shape (2,)."""
        return self._pair("_y_d", 0)

    @property  # type: ignore[override]
    def yd_dot(self) -> np.ndarray:
        """Its time derivative, rad/s, shape (2,)."""
        return self._pair("_yd_dot", 2)

    @property  # type: ignore[override]
    def yd_ddot(self) -> np.ndarray:
        """Its second time derivative, rad/s^2, shape (2,)."""
        return self._pair("_yd_ddot", 4)


_NO_DIAGNOSTICS = object()   # ControlOutput's default: a new empty dict


@dataclass(frozen=True)
class ControlOutput:
    """Result of one controller step.

    Attributes
    ----------
    u_d
        Desired input ``[Vp, Vy]`` before backlash, V, shape (2,). Always finite.
    diagnostics
        Named internal signals for logging (floats or small arrays, SI units).
    """

    u_d: np.ndarray
    diagnostics: dict[str, float | np.ndarray] = field(default_factory=dict)

    def __init__(self, u_d: np.ndarray,
                 diagnostics: Mapping[str, float | np.ndarray] | object = _NO_DIAGNOSTICS
                 ) -> None:
        # As Reference.__init__: the generated frozen __init__, fields stored directly.
        d = self.__dict__
        d["u_d"] = u_d
        d["diagnostics"] = {} if diagnostics is _NO_DIAGNOSTICS else diagnostics


class DiagnosticsLayout:
    """Names and sizes of diagnostics packed into one flat float vector.

    A controller builds one layout at construction and, each step, one flat vector of
    ``size`` floats; :class:`PackedDiagnostics` gives it the read-only mapping interface of
    a plain dict, and a run log can store the whole row with a single copy.

    Parameters
    ----------
    fields
        ``(name, n)`` pairs in packing order: ``n = 0`` is a scalar (read back as a
        ``float``), ``n >= 1`` a vector of shape ``(n,)``.
    """

    __slots__ = ("fields", "index", "size")

    def __init__(self, fields: Sequence[tuple[str, int]]) -> None:
        self.fields = tuple((str(name), int(n)) for name, n in fields)
        self.index: dict[str, tuple[int, int]] = {}
        offset = 0
        for name, n in self.fields:
            if name in self.index or n < 0:
                raise ValueError(f"bad or repeated diagnostics field {name!r} ({n})")
            self.index[name] = (offset, n)
            offset += max(n, 1)
        self.size = offset

    def unpack(self, packed: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of packed rows: ``(..., size)`` -> ``{name: (...) or (..., n)}``."""
        return {name: packed[..., offset] if n == 0 else packed[..., offset:offset + n]
                for name, (offset, n) in self.index.items()}


class PackedDiagnostics(Mapping):
    """A dict-like view of one step's diagnostics stored in one flat array.

    Parameters
    ----------
    layout
        The :class:`DiagnosticsLayout` that names the entries.
    packed
        The values, shape ``(layout.size,)``; owned by this object (a fresh array per step).
    """

    __slots__ = ("layout", "packed")

    def __init__(self, layout: DiagnosticsLayout, packed: np.ndarray) -> None:
        self.layout = layout
        self.packed = packed

    def __getitem__(self, key: str) -> float | np.ndarray:
        offset, n = self.layout.index[key]
        if n == 0:
            return float(self.packed[offset])
        return self.packed[offset:offset + n]

    def __iter__(self) -> Iterator[str]:
        return iter(self.layout.index)

    def __len__(self) -> int:
        return len(self.layout.index)

    def __repr__(self) -> str:
        return f"PackedDiagnostics({dict(self)!r})"


@runtime_checkable
class Controller(Protocol):
    """What the closed loop, the HAL and replay need from a control law.

    Attributes
    ----------
    name
        Registry name (one of ``controllers.CONTROLLER_NAMES`` for the built-in laws).
    dt
        Control period, s, fixed at construction.
    """

    name: str
    dt: float

    def reset(self) -> None:
        """Return every internal state (weights, integrators, memories) to its initial value."""
        ...

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One control step at time ``t`` (s) from ``[theta, psi, theta_dot, psi_dot]``."""
        ...

    def describe(self) -> dict[str, Any]:
        """Gains and settings, JSON-serialisable, for recording metadata."""
        ...


def as_pair(value: Any, name: str) -> np.ndarray:
    """A float array of shape (2,) from a scalar or a length-2 sequence.

    Raises
    ------
    ValueError
        If ``value`` has another shape.
    """
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(2, float(arr))
    if arr.ndim == 2 and arr.shape == (2, 2):
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            raise ValueError(f"{name} must be diagonal, got {arr.tolist()}")
        arr = np.diag(arr).copy()
    if arr.shape != (2,):
        raise ValueError(f"{name} must be a scalar, a pair or a diagonal 2x2, got shape "
                         f"{arr.shape}")
    return arr


def as_state(measured_state: Any, name: str = "controller",
             t: float = float("nan")) -> np.ndarray:
    """Validate and return the measured state as a float array of shape (4,).

    Raises
    ------
    ValueError
        Wrong shape.
    NonFiniteOutput
        A NaN/Inf entry (the output would be non-finite; ``what="measured_state"``).
    """
    x = np.asarray(measured_state, dtype=float)
    if x.shape != (4,):
        raise ValueError(f"measured_state must have shape (4,), got {x.shape}")
    if not np.isfinite(x).all():
        raise NonFiniteOutput(name, "measured_state", t)
    return x


def state_floats(measured_state: Any, name: str = "controller",
                 t: float = float("nan")) -> tuple[float, float, float, float]:
    """:func:`as_state` as four Python floats (the scalar hot path of the control laws).

    Raises the same errors as :func:`as_state`.
    """
    if type(measured_state) is np.ndarray and measured_state.shape == (4,):
        th, ps, thd, psd = measured_state.tolist()
    else:
        th, ps, thd, psd = as_state(measured_state, name, t).tolist()
    th, ps, thd, psd = float(th), float(ps), float(thd), float(psd)
    if not (math.isfinite(th) and math.isfinite(ps) and math.isfinite(thd)
            and math.isfinite(psd)):
        raise NonFiniteOutput(name, "measured_state", t)
    return th, ps, thd, psd


def pair_floats(value: Any) -> tuple[float, float]:
    """Two Python floats from a length-2 array or sequence (no validation beyond unpacking)."""
    if type(value) is np.ndarray:
        a, b = value.tolist()
    else:
        a, b = value
    return float(a), float(b)


def reference_floats(reference: Any) -> tuple[float, float, float, float, float, float]:
    """``(y_d[0], y_d[1], yd_dot[0], yd_dot[1], yd_ddot[0], yd_ddot[1])`` of a reference
    sample as Python floats (what a law reads every step): a :class:`FloatReference`'s own,
    else through :func:`pair_floats` of its arrays."""
    if type(reference) is FloatReference:
        return reference.floats  # type: ignore[no-any-return]
    return (*pair_floats(reference.y_d), *pair_floats(reference.yd_dot),
            *pair_floats(reference.yd_ddot))


def sign(x: float) -> float:
    """``np.sign`` of one Python float (NaN stays NaN)."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x * 0.0)


def checked_output(name: str, t: float, u_d: np.ndarray) -> np.ndarray:
    """Return ``u_d`` if it is finite, else raise :class:`NonFiniteOutput`."""
    if not (math.isfinite(u_d[0]) and math.isfinite(u_d[1])):
        raise NonFiniteOutput(name, "u_d", t)
    return u_d


def check_dt(dt: float) -> float:
    """Validate a control period, s."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a positive finite period in s, got {dt!r}")
    return dt


def json_ready(value: Any) -> Any:
    """Convert numpy arrays and scalars (also nested in dicts/lists) to plain Python."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value
