"""Typed errors raised by the twin, its HAL and its tools."""

from __future__ import annotations

__all__ = ["TwinError", "NonFiniteCommand", "SimulationUnstable", "TimingError", "RecordingError"]


class TwinError(RuntimeError):
    """Base class of the twin's errors."""


class NonFiniteCommand(TwinError, ValueError):
    """A commanded voltage was NaN or Inf; the state was left untouched."""


class SimulationUnstable(TwinError):
    """MuJoCo raised a new warning or the state became non-finite."""


class TimingError(TwinError, ValueError):
    """The control period is not a whole multiple of the physics timestep."""


class RecordingError(RuntimeError):
    """A recording cannot be written or read (missing, corrupt, truncated, foreign)."""
