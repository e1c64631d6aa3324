"""Faults the served twin can inject, for HIL tests of the host (``rig --inject``).

The link faults (``drop``, ``delay``) are a transport decorator, :class:`FaultyTransport`:
the rig's transport wrapped, so that every datagram either way passes them. The operator's
(``estop``) and the sensor's (``freeze``, ``nan``, ``glitch``) are the rig server's: they act
on the session and on the state it sends.

Like PX4 SITL's failure injection: a fault starts at a run time ``T`` (simulated seconds
since the arm in lockstep, wall-clock seconds since the arm in real time) and either
happens once or lasts to the end of the session.

============ ============================================================ =======
spec         what the rig does from T on                                  kind
============ ============================================================ =======
``estop``    disarms, as an operator's e-stop (stop cause ``estop``)      once
``drop:P``   loses each datagram, both ways, with probability P           lasting
``delay:MS`` holds every outgoing datagram MS milliseconds                lasting
``freeze``   repeats the measured state of T, and its time, in every      lasting
             sample (a stuck estimator: the samples keep coming)
``nan``      sends one sample whose measured state is NaN                 once
``glitch``   sends one sample whose pitch encoder jumped by 1.5 rad       once
============ ============================================================ =======
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.hal.mavlink.link import mavlink2

__all__ = ["Fault", "parse_fault", "FAULT_KINDS", "GLITCH_RAD", "SENSOR_FAULTS",
           "LINK_FAULTS", "FaultyTransport", "SensorFaultInjection"]

log = logging.getLogger("twin.hal.mavlink.server")   # the served rig's log: its faults

#: Fault names and whether they take an argument.
FAULT_KINDS = {"estop": False, "drop": True, "delay": True, "freeze": False, "nan": False,
               "glitch": False}
#: The faults of the measurement (as opposed to the link or the operator): the rig reports
#: each in every later sample of the session (``ACTUATOR_OUTPUT_STATUS.active`` bit 29).
SENSOR_FAULTS = frozenset({"freeze", "nan", "glitch"})
#: The faults of the link: :class:`FaultyTransport` injects them.
LINK_FAULTS = frozenset({"drop", "delay"})
#: Size of the encoder jump of ``glitch``, rad (past the pitch stops from anywhere inside
#: them, so a host's envelope must catch it).
GLITCH_RAD = 1.5


@dataclass
class Fault:
    """One injected fault.

    Attributes
    ----------
    kind
        One of :data:`FAULT_KINDS`.
    at_s
        Start, s of run time.
    value
        ``drop``: loss probability in [0, 1]; ``delay``: hold time, s; else unused.
    fired
        A one-shot fault has happened.
    """

    kind: str
    at_s: float = 0.0
    value: float = 0.0
    fired: bool = False

    @property
    def once(self) -> bool:
        """Whether the fault happens once (else it lasts)."""
        return self.kind in ("estop", "nan", "glitch")

    def spec(self) -> str:
        """The ``--inject`` spelling of this fault."""
        arg = {"drop": f":{self.value:g}", "delay": f":{self.value * 1e3:g}"}.get(self.kind, "")
        return f"{self.kind}{arg}@{self.at_s:g}"


def parse_fault(spec: str) -> Fault:
    """Parse ``FAULT[@T]`` (``estop@3``, ``drop:0.05``, ``delay:20@1``, ``freeze@2`` ...).

    Raises
    ------
    ValueError
        Unknown fault, missing or bad argument, or a bad time; the message names the spec.
    """
    head, sep, at = spec.partition("@")
    name, colon, arg = head.partition(":")
    if name not in FAULT_KINDS:
        raise ValueError(f"unknown fault {spec!r}: expected one of "
                         f"{', '.join(k + (':X' if a else '') for k, a in FAULT_KINDS.items())}"
                         " optionally followed by @T (s)")
    try:
        t = float(at) if sep else 0.0
    except ValueError:
        raise ValueError(f"fault {spec!r}: time {at!r} is not a number of seconds") from None
    if not math.isfinite(t):
        raise ValueError(f"fault {spec!r}: time {at!r} is not a finite number of seconds")
    if t < 0:
        raise ValueError(f"fault {spec!r}: time must be >= 0 s")
    if FAULT_KINDS[name] != bool(colon):
        raise ValueError(f"fault {spec!r}: {name} " + ("needs an argument (drop:P, delay:MS)"
                                                       if FAULT_KINDS[name] else
                                                       "takes no argument"))
    value = 0.0
    if colon:
        try:
            value = float(arg)
        except ValueError:
            raise ValueError(f"fault {spec!r}: {arg!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError(f"fault {spec!r}: {arg!r} is not a finite number")
        if name == "drop" and not 0.0 <= value <= 1.0:
            raise ValueError(f"fault {spec!r}: the loss probability must be in [0, 1]")
        if name == "delay":
            if not 0.0 <= value <= 10_000.0:
                raise ValueError(f"fault {spec!r}: the delay must be in [0, 10000] ms")
            value *= 1e-3
    return Fault(name, t, value)


class FaultyTransport:
    """A transport with the injected link faults: ``drop:P`` loses each datagram, both ways,
    with probability P; ``delay:MS`` holds every outgoing datagram MS ms (sent by a later
    :meth:`recv` or :meth:`flush`, in order). Everything else is the wrapped transport's.

    Parameters
    ----------
    inner
        The transport (:mod:`twin.hal.mavlink.transports`).
    faults
        The injected faults; only the link's (:data:`LINK_FAULTS`) act here.
    run_time
        Run seconds of the fault schedule at a clock time, or None while no fault may act
        (the rig is not armed).
    on_fired
        Called once per fault the first time it acts (for the rig's log and stats).
    seed
        Seed of the losses.
    clock
        The clock ``run_time`` takes, s.
    """

    #: no kernel-timed read past the faults: every read goes through :meth:`recv`
    recv_wait = None

    def __init__(self, inner: Any, faults: list[Fault], *,
                 run_time: Callable[[float], float | None],
                 on_fired: Callable[[Fault], None], seed: int = 0,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.inner = inner
        self.datagram = inner.datagram
        self.faults = [f for f in faults if f.kind in LINK_FAULTS]
        self._run_time, self._on_fired, self._clock = run_time, on_fired, clock
        self._rng = np.random.default_rng(seed)
        self._held: list[tuple[float, int, bytes, Any]] = []
        self._n_held = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)   # fileno, local, filenos, prioritise, closed, ...

    @property
    def next_due(self) -> float | None:
        """Clock time of the next held datagram, or None."""
        return self._held[0][0] if self._held else None

    def send(self, data: bytes, addr: Any) -> None:
        """Send ``data`` to ``addr`` through the loss and the delay."""
        now = self._clock()
        if self._lost(now):
            return
        hold = self._hold(now)
        if hold > 0.0:
            self._n_held += 1
            heapq.heappush(self._held, (now + hold, self._n_held, data, addr))
            return
        self.inner.send(data, addr)

    def recv(self, first: bool = False) -> list[tuple[bytes, Any]]:
        """What arrived, less the datagrams lost; sends the held datagrams now due."""
        now = self._clock()
        self.flush(now)
        got = self.inner.recv(first)
        if got and self.faults:
            got = [d for d in got if not self._lost(now)]
        return got

    def flush(self, now: float) -> None:
        """Send the held datagrams due by ``now``."""
        held = self._held
        while held and held[0][0] <= now:
            _, _, data, addr = heapq.heappop(held)
            self.inner.send(data, addr)

    def _due(self, kind: str, now: float) -> list[Fault]:
        t = self._run_time(now) if self.faults else None
        if t is None:
            return []
        due = [f for f in self.faults if f.kind == kind and t >= f.at_s]
        for f in due:
            if not f.fired:
                f.fired = True
                self._on_fired(f)
        return due

    def _lost(self, now: float) -> bool:
        return any(self._rng.random() < f.value for f in self._due("drop", now))

    def _hold(self, now: float) -> float:
        return max((f.value for f in self._due("delay", now)), default=0.0)

    def close(self) -> None:
        """Close the wrapped transport (held datagrams are dropped)."""
        self._held.clear()
        self.inner.close()



class SensorFaultInjection:
    """The served rig's sensor faults (``freeze``, ``nan``, ``glitch``) applied to the state
    it sends, and the record of every fault that fired. A mixin of
    :class:`~twin.hal.mavlink.server.RigServer`, on its state (``faults``, ``stats``,
    ``sensor_fault``, ``session``)."""

    def _sensor_faults(self, t_meas: float, meas: np.ndarray, now: float
                       ) -> tuple[float, np.ndarray]:
        """The measurement time and state to send, after the sensor faults due at ``now``."""
        t = self.run_time(now)
        for f in self.faults:
            if t < f.at_s or (f.once and f.fired):
                continue
            if f.kind == "freeze":
                if not f.fired:  # a stuck estimator: its last state (and time) from now on
                    self._fired(f)
                    self._frozen = (t_meas, meas.copy())
                t_meas, meas = self._frozen
            elif f.kind == "nan":
                self._fired(f)
                meas = np.full(4, np.nan)
            elif f.kind == "glitch":
                self._fired(f)
                meas = meas.copy()
                meas[0] += GLITCH_RAD
        return t_meas, meas

    def _fired(self, f: Fault) -> None:
        f.fired = True
        self.stats.faults.append(f.spec())
        log.warning("injected fault: %s", f.spec())
        if f.kind in SENSOR_FAULTS and not self.sensor_fault:
            self.sensor_fault = True
            if self.session is not None:
                self._status(mavlink2.MAV_SEVERITY_CRITICAL, f"sensor fault: {f.kind}",
                             self.session.addr)
