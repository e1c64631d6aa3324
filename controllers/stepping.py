"""One step per law: a baseline's whole step is one function, run on floats or on arrays.

A baseline law (SMC, LQR+I, PID) writes its step once, as its method ``step(ops, th, ps,
thd, psd, ydp, ydy, vdp, vdy, adp, ady, state) -> (u0, u1, diagnostics, state)``: plain
arithmetic on per-axis values, with the few operations that differ between Python floats
and numpy arrays (clip, sign, select, cos) taken from ``ops``. The single-rig law
(:class:`SteppedLaw`) runs it on Python floats with :data:`FLOATS`; the batched law
(:class:`controllers.batch_base.BatchOfLaw`) runs the same method on (N,) columns with
:data:`ARRAYS`. Each pair of operations gives the same float for the same input (IEEE
arithmetic; ``math.cos`` and ``np.cos`` agree bit for bit here, which
``tests/test_controllers_batch.py`` holds), so every rig of the batch gets, bit for bit,
what the single-rig law gives for that rig.

``state`` is the law's per-rig memory as a tuple of floats (or (N,) columns) named by
``state_fields``; ``diagnostics`` a tuple in the order of the law's ``DIAGNOSTICS`` layout.
Nothing is committed until ``u_d`` is checked finite.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from controllers.base import (
    ControlOutput,
    DiagnosticsLayout,
    PackedDiagnostics,
    Reference,
    reference_floats,
    sign,
    state_floats,
)
from controllers.errors import NonFiniteOutput

__all__ = ["Ops", "FLOATS", "ARRAYS", "SteppedLaw"]


class Ops(NamedTuple):
    """The operations a law's step needs that Python floats and numpy arrays spell apart."""

    clip: Callable[[Any, Any, Any], Any]
    """``clip(x, lo, hi)``."""
    sign: Callable[[Any], Any]
    """``sign(x)`` (NaN stays NaN)."""
    where: Callable[[Any, Any, Any], Any]
    """``where(condition, a, b)``."""
    cos: Callable[[Any], Any]
    """``cos(x)``."""


def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _where(condition: bool, a: Any, b: Any) -> Any:
    return a if condition else b


#: The operations on Python floats (the single-rig laws).
FLOATS = Ops(clip=_clip, sign=sign, where=_where, cos=math.cos)
#: The operations on numpy arrays, one entry per rig (the batched laws).
ARRAYS = Ops(clip=np.clip, sign=np.sign, where=np.where, cos=np.cos)


class SteppedLaw:
    """The single-rig ``compute`` and ``reset`` of a law whose step is one method.

    A subclass sets ``name``, ``dt``, ``DIAGNOSTICS`` and ``state_fields`` and writes
    ``step`` (see the module docstring); ``reset`` zeroes the per-rig memory.
    """

    name: str
    dt: float
    DIAGNOSTICS: DiagnosticsLayout
    state_fields: tuple[str, ...] = ()
    state: tuple[float, ...] = ()

    def step(self, ops: Ops, th: Any, ps: Any, thd: Any, psd: Any, ydp: Any, ydy: Any,
             vdp: Any, vdy: Any, adp: Any, ady: Any, state: tuple[Any, ...]
             ) -> tuple[Any, Any, tuple[Any, ...], tuple[Any, ...]]:
        """One step: ``(u0, u1, diagnostics, state)`` (see the module docstring)."""
        raise NotImplementedError

    @property
    def memory(self) -> np.ndarray:
        """The per-rig memory named by ``state_fields``, shape (len(state_fields),) (a copy)."""
        return np.array(self.state)

    def reset(self) -> None:
        """Every per-rig memory (``state_fields``) back to 0."""
        self.state = (0.0,) * len(self.state_fields)

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step of :meth:`step` on Python floats; the diagnostics of ``DIAGNOSTICS``.

        Raises
        ------
        NonFiniteOutput
            A non-finite measured state or ``u_d`` (the memory is then left unchanged).
        """
        th, ps, thd, psd = state_floats(measured_state, self.name, t)
        ydp, ydy, vdp, vdy, adp, ady = reference_floats(reference)
        u0, u1, diag, state = self.step(FLOATS, th, ps, thd, psd, ydp, ydy, vdp, vdy, adp,
                                        ady, self.state)
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise NonFiniteOutput(self.name, "u_d", t)
        self.state = state
        return ControlOutput(np.array((u0, u1)),
                             PackedDiagnostics(self.DIAGNOSTICS, np.array(diag, dtype=float)))
