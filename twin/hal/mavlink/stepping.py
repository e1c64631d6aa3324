"""The rig server's two stepping modes, and the free-running loop's timing.

- :class:`Lockstep` (PX4-SITL style): the twin steps exactly one control period for each
  owner's ``HIL_ACTUATOR_CONTROLS`` whose step number equals its own (the server does that
  as the message arrives); this loop only waits for messages, spinning while a run steps
  (its next command comes within microseconds) and sleeping in ``select`` between runs.
- :class:`FreeRunning`: the twin steps at the preset's control rate on the wall clock
  (coarse sleep, then a short spin to the deadline) and applies the latest command; each
  cycle's start is recorded (:class:`CycleTimes`) for the period jitter and overruns.

Both drive a :class:`~twin.hal.mavlink.server.RigServer` through its serving interface
(``poll``, ``handle``, ``housekeeping``, ``run_cycle``).
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from twin.hal.mavlink.profile import LOCKSTEP_SPIN_S

if TYPE_CHECKING:
    from twin.hal.mavlink.server import RigServer

__all__ = ["Lockstep", "FreeRunning", "CycleTimes", "timing_summary"]

#: sleep until this close to a deadline, then spin: sleep overshoots by about 80 us (p50)
#: here; a longer spin buys little and costs a core's share on a loaded machine
_SPIN_S = 0.0002
#: cycle starts kept (a ring: the newest)
_TIMING_CAPACITY = 1 << 20
#: lockstep: a run is stepping while its last command is this recent, s
_BUSY_S = 0.05
#: lockstep: the longest sleep in select, s
_IDLE_WAIT_S = 0.005


def timing_summary(starts: np.ndarray, period: float, overruns: int) -> dict[str, float]:
    """Period jitter of a free-running loop from its cycle start times.

    Parameters
    ----------
    starts
        Wall-clock start time of each cycle, s.
    period
        Nominal period, s.
    overruns
        Cycles whose work ended after the next cycle was due.

    Returns
    -------
    dict
        ``cycles``, ``period_s``, ``mean_period_s`` and the absolute period error
        ``|dt - period|`` percentiles ``jitter_p50_s``, ``jitter_p99_s``, ``jitter_max_s``,
        plus ``overruns``.
    """
    dt = np.diff(np.asarray(starts, dtype=float))
    if dt.size == 0:
        return {"cycles": int(len(starts)), "period_s": period, "overruns": int(overruns)}
    err = np.abs(dt - period)
    return {
        "cycles": int(len(starts)),
        "period_s": period,
        "mean_period_s": float(np.mean(dt)),
        "jitter_p50_s": float(np.percentile(err, 50)),
        "jitter_p99_s": float(np.percentile(err, 99)),
        "jitter_max_s": float(np.max(err)),
        "overruns": int(overruns),
    }


class CycleTimes:
    """The start time of each free-running cycle (a ring of the newest) and the overruns."""

    def __init__(self, period: float, capacity: int = _TIMING_CAPACITY) -> None:
        self.period = float(period)
        self._starts = np.zeros(capacity)
        self._n = 0
        self.overruns = 0

    def mark(self, start: float) -> None:
        """A cycle started at ``start`` (s)."""
        self._starts[self._n % len(self._starts)] = start
        self._n += 1

    def overrun(self) -> None:
        """The cycle's work ended after the next one was due."""
        self.overruns += 1

    def summary(self) -> dict[str, float]:
        """:func:`timing_summary` of the recorded cycles, oldest first."""
        cap = len(self._starts)
        if self._n > cap:
            k = self._n % cap
            starts = np.concatenate((self._starts[k:], self._starts[:k]))
        else:
            starts = self._starts[:self._n]
        return timing_summary(starts, self.period, self.overruns)


class Lockstep:
    """Serve ``server`` in lockstep until ``stop`` or ``t_end`` (perf_counter s)."""

    def __init__(self, server: RigServer) -> None:
        self.server = server

    def run(self, stop: threading.Event, t_end: float) -> None:
        srv = self.server
        clock = time.perf_counter
        while not stop.is_set() and clock() < t_end:
            timeout = _IDLE_WAIT_S
            faults = srv.link_faults   # srv.next_held_datagram(), inlined
            due = None if faults is None else faults.next_due
            if due is not None:
                timeout = min(timeout, max(due - clock(), 0.0))
            # while a run steps, its next command comes within microseconds: spin for it
            # rather than sleep (no wake-up latency); between runs, sleep in select
            last = srv.last_command_wall
            busy = srv.armed and last is not None and clock() - last < _BUSY_S
            msgs = srv.conn.poll(timeout, LOCKSTEP_SPIN_S if busy else 0.0, busy)
            srv.handle(msgs, clock())
            srv.housekeeping(clock())


class FreeRunning:
    """Serve ``server`` in real time at its control period until ``stop`` or ``t_end``,
    recording each cycle's start in ``times``."""

    def __init__(self, server: RigServer, times: CycleTimes) -> None:
        self.server = server
        self.times = times

    def run(self, stop: threading.Event, t_end: float) -> None:
        srv, times = self.server, self.times
        T = srv.period
        clock = time.perf_counter
        deadline = clock()
        while not stop.is_set() and deadline < t_end:
            start = clock()
            times.mark(start)
            srv.handle(srv.conn.poll(0.0), start)
            srv.housekeeping(start)
            srv.run_cycle()
            end = clock()
            deadline += T
            if end > deadline:
                times.overrun()
                if end > deadline + T:  # missed whole ticks: re-anchor, do not burst
                    deadline += T * math.floor((end - deadline) / T)
            remaining = deadline - clock()
            if remaining > _SPIN_S:
                time.sleep(remaining - _SPIN_S)
            while clock() < deadline:
                pass
