"""Wall-clock pacing of a lockstep rig, for watching a simulated run live.

The ``sim:`` rig advances one control period per command, as fast as the physics allows
(the 25 s paper scenario takes about a second). :class:`WallClockPacer` wraps any rig and
holds each :meth:`read` back until the wall clock has reached the sample's rig time, so the
run takes as long as the real rig would and a live viewer (``--spawn``) shows it at its
real speed.

Deadlines are absolute (start + rig time), so the few sleeps that overshoot do not add
up. A loop that falls more than ``max_lag_s`` behind (a loaded machine) is re-anchored
rather than run in a burst to catch up; :attr:`WallClockPacer.late` counts those.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from twin.hal.base import Rig, StateSample

__all__ = ["WallClockPacer", "MAX_LAG_S"]

#: How far behind the wall clock a paced loop may fall before it is re-anchored, s.
MAX_LAG_S = 0.1


class WallClockPacer:
    """``rig`` paced at wall-clock time; every other attribute is the wrapped rig's.

    Parameters
    ----------
    rig
        Any :class:`~twin.hal.base.Rig` whose sample time is its own clock (``sim:``).
    max_lag_s
        Re-anchor instead of catching up once this far behind, s.
    clock, sleep
        Wall clock (s) and sleep function (tests pass fakes).
    """

    def __init__(self, rig: Rig, *, max_lag_s: float = MAX_LAG_S,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not max_lag_s > 0:
            raise ValueError(f"max_lag_s must be > 0, got {max_lag_s!r}")
        self.rig = rig
        self.max_lag_s = float(max_lag_s)
        self._clock, self._sleep = clock, sleep
        self._origin: float | None = None   # wall time of rig time 0
        self.late = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.rig, name)

    def open(self) -> None:
        """Open the rig; the wall clock is anchored at the first sample."""
        self.rig.open()
        self._origin = None
        self.late = 0

    def read(self) -> StateSample:
        """The rig's sample, returned no earlier than its rig time on the wall clock."""
        sample = self.rig.read()
        now = self._clock()
        if self._origin is None:
            self._origin = now - sample.t
        wait = self._origin + sample.t - now
        if wait > 0:
            self._sleep(wait)
        elif wait < -self.max_lag_s:
            self._origin -= wait
            self.late += 1
        return sample
