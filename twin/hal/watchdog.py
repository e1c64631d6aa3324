"""The served rig's watchdog, on its own thread: it does not wait for the serving loop.

The serving loop of a free-running rig checked the age of the owner's last command once per
cycle; a loop starved of CPU then checked late (one trip came at 227 ms under load, against
the 50 ms promised). :class:`CommandWatchdog` instead sleeps until the moment the coming
period would run on a command older than ``limit_s`` (``last + limit_s - period``) and trips
then, whatever the serving loop is doing:

- the trip itself is a few assignments (the latch flag the serving loop reads before every
  step, and zero outputs), done on this thread;
- reporting (log, ``STATUSTEXT``, ``--stats``) is left to the serving loop, which picks the
  trip up at its next cycle (:meth:`take_trip`): the MAVLink codec is not thread-safe;
- the loop allocates no containers, and ``heli2dof rig`` calls :func:`gc.freeze` before it
  serves, moving everything already allocated out of the collector's reach, so that a
  collection has little to stall the process with;
- ``rt_priority`` asks the OS for ``SCHED_FIFO`` at that priority for this thread
  (:func:`os.sched_setscheduler`); where the OS refuses (no privilege, not Linux) it says so
  and runs at normal priority (:attr:`CommandWatchdog.rt_status`).

It remains a process of a general-purpose OS: a board's hardware watchdog (the ``quanser:``
backend arms the HIL board's) is the real answer on a lab rig.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

__all__ = ["CommandWatchdog"]

log = logging.getLogger(__name__)

_MAX_SLEEP_S = 0.002   # wake at least this often (a new command moves the deadline)


class CommandWatchdog:
    """Trip ``limit_s`` after the last :meth:`feed`, one ``period`` early (see module).

    Parameters
    ----------
    limit_s
        Zero the outputs once the coming period would run on a command this old, s.
    period
        The rig's control period, s.
    on_trip
        Called on this thread at the trip with the command's age, s; it must only set flags.
    rt_priority
        ``SCHED_FIFO`` priority for this thread (1-99), or None for the normal scheduler.
    clock
        Monotonic clock, s.
    """

    def __init__(self, limit_s: float, period: float, on_trip: Callable[[float], None], *,
                 rt_priority: int | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.limit_s, self.period = float(limit_s), float(period)
        #: the command age at which it trips: ``limit_s - period`` (the coming period would
        #: end on a command older than the limit); stated in each trip's report
        self.lead = self.limit_s - self.period
        self.on_trip = on_trip
        self.rt_priority = rt_priority
        self.rt_status = "normal scheduler"
        self._clock = clock
        self._last: float | None = None   # the owner's last command (None: disarmed)
        self._trip: tuple[float, float] | None = None   # (clock, age) not yet reported
        self._tripped_for: float | None = None   # the command a trip was for
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name="heli2dof-rig-watchdog")

    def start(self) -> None:
        """Start the thread (``heli2dof rig`` calls :func:`gc.freeze` before serving; a
        library user may too)."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def feed(self, t: float) -> None:
        """The owner's command arrived at ``t`` (clock, s)."""
        self._last = t

    def disarm(self) -> None:
        """No command to watch (disarmed, latched, or a new session before its first
        command)."""
        self._last = None

    def take_trip(self) -> tuple[float, float] | None:
        """The trip not yet reported, ``(clock s, command age s)``, once."""
        trip, self._trip = self._trip, None
        return trip

    def _set_priority(self) -> None:
        prio = self.rt_priority
        if prio is None:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(prio)))
        except (AttributeError, OSError) as exc:  # not Linux, or no privilege
            self.rt_status = f"SCHED_FIFO {prio} refused ({exc}): normal scheduler"
            log.warning("--rt-priority %d: the OS refused SCHED_FIFO for the watchdog "
                        "thread (%s); it runs at normal priority", prio, exc)
        else:
            self.rt_status = f"SCHED_FIFO {prio}"
            log.info("rig watchdog thread at SCHED_FIFO priority %d", prio)

    def _run(self) -> None:
        self._set_priority()
        clock, stop, sleep = self._clock, self._stop, time.sleep
        lead = self.lead
        while not stop.is_set():
            last = self._last
            if last is None:
                sleep(_MAX_SLEEP_S)
                continue
            now = clock()
            wait = last + lead - now
            if wait > 0.0:
                sleep(wait if wait < _MAX_SLEEP_S else _MAX_SLEEP_S)
                continue
            self.trip(now, last)

    def trip(self, now: float, last: float) -> None:
        """Trip for the command of ``last`` (once per command, from this thread or from the
        serving loop's own check, whichever sees it first)."""
        with self._lock:
            if self._tripped_for == last or (self._last is not None and self._last > last):
                return   # tripped already, or a newer command came meanwhile
            self._tripped_for = last
            self._last = None
            self._trip = (now, now - last)
            self.on_trip(now - last)
