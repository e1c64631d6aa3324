"""Reference trajectories y_d(t) with analytic first and second derivatives.

The default is the reference of Zhao et al. (2023), section 4.1:
``y_d = [10 pi sin(t) / 180, 20 pi sin(t) / 180]`` rad (:class:`PaperSinusoid`). The others
are lab test signals. Each generator gives a :class:`~controllers.base.Reference` at one time
(``ref(t)``) and arrays over many times (``ref.evaluate(times)`` -> three (N, 2) arrays), for
logging bounds and batch runs.

Piecewise signals (:class:`Step`, :class:`SquareWave`, :class:`Ramp` corners) use their
one-sided derivative away from the discontinuity and zero (Step, SquareWave) or the right
derivative (Ramp) at it: the Dirac impulses of the true derivative are not represented.
A step larger than a barrier controller's ``k_a`` breaches its constraint by design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.base import FloatReference, Reference, as_pair

__all__ = ["ReferenceGenerator", "Sinusoid", "PaperSinusoid", "Step", "SquareWave", "Ramp",
           "REFERENCE_NAMES", "make_reference"]


class ReferenceGenerator:
    """Base class: subclasses implement :meth:`evaluate`."""

    name = "reference"

    def evaluate(self, times: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(y_d, yd_dot, yd_ddot)`` at ``times`` (N,), s; each of shape (N, 2)."""
        raise NotImplementedError

    def __call__(self, t: float) -> Reference:
        """The reference sample at time ``t``, s."""
        y, yd, ydd = self.evaluate(np.array([float(t)]))
        return Reference(y[0], yd[0], ydd[0])

    def describe(self) -> dict[str, Any]:
        """Name and parameters (JSON-ready)."""
        out: dict[str, Any] = {"name": self.name}
        for k, v in vars(self).items():
            if k.startswith("_"):        # private caches are not parameters
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


_sin, _cos = math.sin, math.cos   # module-level: looked up per sample


def _times(times: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(times, dtype=float))[:, None]


def _pair_field(obj: Any, *names: str) -> None:
    for n in names:
        object.__setattr__(obj, n, as_pair(getattr(obj, n), n))


@dataclass(frozen=True, eq=False)
class Sinusoid(ReferenceGenerator):
    """``y_d = offset + amplitude sin(2 pi f t + phase)``.

    Parameters
    ----------
    amplitude
        Per axis, rad.
    frequency_hz
        Frequency, Hz.
    phase
        Per axis (or scalar), rad.
    offset
        Per axis (or scalar), rad.
    """

    amplitude: Any = (0.0, 0.0)
    frequency_hz: float = 1.0 / (2.0 * math.pi)
    phase: Any = 0.0
    offset: Any = 0.0
    name: str = field(default="sinusoid", init=False)

    def __post_init__(self) -> None:
        _pair_field(self, "amplitude", "phase", "offset")
        if not self.frequency_hz >= 0:
            raise ValueError(f"frequency_hz must be >= 0, got {self.frequency_hz!r}")
        w = 2.0 * math.pi * self.frequency_hz
        (a0, a1), (p0, p1), (o0, o1) = (self.amplitude.tolist(), self.phase.tolist(),
                                        self.offset.tolist())
        # What __call__ needs, fixed at construction: its products grouped as the formula
        # groups them ((a w) cos, ((-a) w w) sin: the same floats), and whether both axes
        # share one phase bit for bit (then one sine and one cosine serve both axes).
        same = p0 == p1 and math.copysign(1.0, p0) == math.copysign(1.0, p1)
        object.__setattr__(self, "_consts", (w, p0, p1, o0, o1, a0, a1, a0 * w, a1 * w,
                                             -a0 * w * w, -a1 * w * w, same))

    def __call__(self, t: float) -> Reference:
        """The reference sample at time ``t``, s (scalar fast path of :meth:`evaluate`).

        Sampled every control step: float math, one sine and cosine per distinct phase, and
        the six floats kept as they are (:class:`~controllers.base.FloatReference`: its
        arrays are made only where something reads them).
        """
        w, p0, p1, o0, o1, a0, a1, aw0, aw1, aww0, aww1, same = self._consts
        wt = w * float(t)
        s0, c0 = _sin(wt + p0), _cos(wt + p0)
        if same:
            s1, c1 = s0, c0
        else:
            s1, c1 = _sin(wt + p1), _cos(wt + p1)
        return FloatReference(o0 + a0 * s0, o1 + a1 * s1, aw0 * c0, aw1 * c1, aww0 * s0,
                              aww1 * s1)

    def evaluate(self, times: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`ReferenceGenerator.evaluate`."""
        w = 2.0 * math.pi * self.frequency_hz
        arg = w * _times(times) + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return self.offset + self.amplitude * s, self.amplitude * w * c, \
            -self.amplitude * w * w * s


def PaperSinusoid() -> Sinusoid:  # noqa: N802 - reads as a class in the registry
    """Zhao et al. (2023) section 4.1: ``[10 pi sin t / 180, 20 pi sin t / 180]`` rad."""
    return Sinusoid(amplitude=(math.radians(10.0), math.radians(20.0)),
                    frequency_hz=1.0 / (2.0 * math.pi))


@dataclass(frozen=True, eq=False)
class Step(ReferenceGenerator):
    """``y_d = offset + amplitude * (t >= t0)``; derivatives zero (see module docstring)."""

    amplitude: Any = (0.0, 0.0)
    t0: float = 0.0
    offset: Any = 0.0
    name: str = field(default="step", init=False)

    def __post_init__(self) -> None:
        _pair_field(self, "amplitude", "offset")

    def evaluate(self, times: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`ReferenceGenerator.evaluate`."""
        t = _times(times)
        y = self.offset + self.amplitude * (t >= self.t0)
        return y, np.zeros_like(y), np.zeros_like(y)


@dataclass(frozen=True, eq=False)
class SquareWave(ReferenceGenerator):
    """``offset + amplitude`` on ``[0, P/2)``, ``offset - amplitude`` on ``[P/2, P)``, periodic.

    Derivatives zero (see module docstring).
    """

    amplitude: Any = (0.0, 0.0)
    period: float = 10.0
    offset: Any = 0.0
    name: str = field(default="square", init=False)

    def __post_init__(self) -> None:
        _pair_field(self, "amplitude", "offset")
        if not self.period > 0:
            raise ValueError(f"period must be > 0, got {self.period!r}")

    def evaluate(self, times: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`ReferenceGenerator.evaluate`."""
        phase = np.mod(_times(times), self.period) / self.period
        y = self.offset + self.amplitude * np.where(phase < 0.5, 1.0, -1.0)
        return y, np.zeros_like(y), np.zeros_like(y)


@dataclass(frozen=True, eq=False)
class Ramp(ReferenceGenerator):
    """``y_d = offset + slope * max(t - t0, 0)``, optionally saturated: ``|y_d - offset| <= limit``.

    Parameters
    ----------
    slope
        Per axis, rad/s.
    t0
        Start time, s.
    offset
        Per axis, rad.
    limit
        Per axis magnitude of the excursion (rad), or ``None`` for an unbounded ramp.
    """

    slope: Any = (0.0, 0.0)
    t0: float = 0.0
    offset: Any = 0.0
    limit: Any = None
    name: str = field(default="ramp", init=False)

    def __post_init__(self) -> None:
        _pair_field(self, "slope", "offset")
        lim = np.full(2, np.inf) if self.limit is None else as_pair(self.limit, "limit")
        if np.any(lim <= 0):
            raise ValueError("limit must be positive")
        object.__setattr__(self, "limit", lim)

    def evaluate(self, times: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`ReferenceGenerator.evaluate`."""
        t = _times(times)
        run = np.maximum(t - self.t0, 0.0)
        raw = self.slope * run
        y = np.clip(raw, -self.limit, self.limit)
        moving = (t >= self.t0) & (np.abs(raw) < self.limit)
        yd = np.where(moving, self.slope, 0.0)
        return self.offset + y, yd, np.zeros_like(y)

    def describe(self) -> dict[str, Any]:
        """Name and parameters (JSON-ready; an unbounded limit is ``None``)."""
        out = super().describe()
        out["limit"] = [float(v) if np.isfinite(v) else None for v in self.limit]
        return out


_REGISTRY = {"paper": PaperSinusoid, "sinusoid": Sinusoid, "step": Step,
             "square": SquareWave, "ramp": Ramp}
REFERENCE_NAMES: tuple[str, ...] = tuple(_REGISTRY)
"""Names accepted by :func:`make_reference` (``"paper"`` is the default)."""


def make_reference(name: str = "paper", **kwargs: Any) -> ReferenceGenerator:
    """Build a reference generator by name; ``kwargs`` are its constructor arguments.

    Raises
    ------
    ValueError
        Unknown name.
    TypeError
        Unknown keyword.
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown reference {name!r}; choose one of "
                         f"{', '.join(REFERENCE_NAMES)}") from None
    return factory(**kwargs)
