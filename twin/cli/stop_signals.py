"""SIGTERM and SIGHUP take the Ctrl-C path: the run stops safely and says how.

Python's default action for SIGTERM and SIGHUP kills the interpreter without running a
``finally`` block: no disarm, no summary, no footer on the recording. ``docker stop``,
systemd, CI timeouts and lab supervisors all send SIGTERM. :func:`stop_on_signals` turns
SIGINT, SIGTERM and SIGHUP into :class:`StopSignal`, a :class:`KeyboardInterrupt`, so that
every command's Ctrl-C path (the closed loop's safe stop, the recorder's finish, the
viewer's cleanup) runs for all three. The command then exits with ``128 + signum``, the
shell's convention for "ended by that signal".
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Iterator

__all__ = ["StopSignal", "STOP_SIGNALS", "SignalGuard", "stop_on_signals", "exit_status",
           "signal_name"]

log = logging.getLogger(__name__)

#: Signals that stop a command the way Ctrl-C does (SIGHUP does not exist on Windows).
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class StopSignal(KeyboardInterrupt):
    """The process was asked to stop by ``signum`` (SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def exit_status(exc: BaseException | None) -> int | None:
    """``128 + signum`` for a stop by signal (130 for a plain Ctrl-C), else None."""
    if isinstance(exc, StopSignal):
        return 128 + exc.signum
    if isinstance(exc, KeyboardInterrupt):
        return 128 + signal.SIGINT
    return None


class SignalGuard:
    """What :func:`stop_on_signals` yields: the first stop signal raises :class:`StopSignal`
    until :meth:`hold`; after that (and for every later signal) it is only recorded.

    Attributes
    ----------
    received
        The first stop signal's number, or None.
    """

    def __init__(self) -> None:
        self.received: int | None = None
        self._raising = True

    def hold(self) -> None:
        """From now on record stop signals instead of raising (the command is finishing:
        printing and writing its summary must not be cut short)."""
        self._raising = False

    def status(self, default: int) -> int:
        """``128 + signum`` if a stop signal arrived, else ``default``."""
        return default if self.received is None else 128 + self.received

    def _handle(self, signum: int, frame: object) -> None:
        name = signal.Signals(signum).name
        if self.received is not None or not self._raising:
            if self.received is None:
                self.received = int(signum)
            log.warning("%s received while stopping: finishing the safe stop first", name)
            return
        self.received = int(signum)
        raise StopSignal(signum)


def signal_name(exc: BaseException | None) -> str | None:
    """``"SIGTERM"`` ... for a stop by signal (``"SIGINT"`` for a plain Ctrl-C), else None."""
    status = exit_status(exc)
    return None if status is None else signal.Signals(status - 128).name


@contextlib.contextmanager
def stop_on_signals() -> Iterator[SignalGuard]:
    """Within the block, the first stop signal raises :class:`StopSignal` in the main
    thread; later ones are logged and ignored, so that the safe stop they would interrupt
    (disarm, flush, close) completes. The previous handlers are restored on exit.

    Outside the main thread (where Python cannot install handlers) this installs nothing.
    """
    guard = SignalGuard()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return
    previous = {sig: signal.signal(sig, guard._handle) for sig in STOP_SIGNALS}
    try:
        yield guard
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
