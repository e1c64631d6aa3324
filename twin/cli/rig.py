"""``heli2dof rig``: serve the twin as a MAVLink rig.

Examples
--------
Terminal 1 (the "rig")::

    heli2dof rig --listen udpin:127.0.0.1:14560 --lockstep

Terminal 2 (the controller PC)::

    heli2dof simulate --rig udpout:127.0.0.1:14560

``--plant URI`` serves any rig instead of the twin, real hardware included (a ``quanser:``
rig, docs/quanser.md): the host then drives it with the whole MAVLink session, signing and
safety profile; a session's start reopens the rig where it rests, its clock paces the steps.

Without ``--lockstep`` the twin runs in real time at the preset's control rate and reports
its period jitter and overruns on exit (after ``--duration``, or on Ctrl-C, SIGTERM or
SIGHUP: the outputs are zeroed, the counters printed and ``--stats`` written, and the exit
status is 128 + the signal number, 143 for SIGTERM). With
``--signing-key-file`` all traffic is MAVLink 2 signed; the host then needs the same file
(``simulate --signing-key-file``); the last signing timestamps persist beside the key file
(``KEY.link1.json``), so a restarted rig cannot be replayed into.

Faults for HIL tests of a host (``--inject``, repeatable; T in run seconds: simulated time
in lockstep, wall-clock time since the arm in real time)::

    heli2dof rig --inject estop@3            # an operator's e-stop 3 s into the run
    heli2dof rig --inject drop:0.05 --inject delay:20@1
    heli2dof rig --inject freeze@2           # samples keep coming with the state of 2 s
    heli2dof rig --inject nan@1 --inject glitch@2
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from twin.cli.parsing import (
    CommandError,
    check_writable,
    ipv6_problem,
    non_negative_int,
    plain,
    positive_number,
    write_output,
)
from twin.cli.stop_signals import STOP_SIGNALS
from twin.plant.params import PRESET_NAMES

__all__ = ["add_parser", "run_rig", "MAX_WATCHDOG_MS", "watchdog_ms"]

log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``rig`` command."""
    p = sub.add_parser("rig", help="serve the twin as a MAVLink rig", description=plain(__doc__))
    p.add_argument("--listen", default="udpin:127.0.0.1:14560", metavar="URI",
                   help="udpin:HOST:PORT (default udpin:127.0.0.1:14560; port 0: any free "
                        "port, printed at start), tcp:HOST:PORT or tcpin:HOST:PORT (both "
                        "listen for TCP hosts: a rig serves, so its tcp: is the host's "
                        "tcp: turned round), udpout:HOST:PORT (send to one host) or a serial "
                        "device; IPv4 addresses or names (no IPv6 yet)")
    p.add_argument("--plant", default="sim:", metavar="URI",
                   help="what is served: sim: (the twin of --params) or any rig URI, e.g. "
                        "quanser:aero@0 (real hardware; docs/quanser.md)")
    p.add_argument("--params", default=None, metavar="PRESET|FILE.toml",
                   help=f"served twin (--plant sim:): {', '.join(PRESET_NAMES)} or a TOML "
                        "file (default paper)")
    p.add_argument("--lockstep", action="store_true",
                   help="step one control period per actuator message (default: real time)")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits, 32 bytes or a passphrase)")
    p.add_argument("--no-backlash", action="store_true", help="twin without gear slack")
    p.add_argument("--lock", choices=("yaw", "pitch"), default=None,
                   help="serve the twin with this axis clamped (identification experiments)")
    p.add_argument("--watchdog-ms", type=watchdog_ms, default=50.0, metavar="MS",
                   help="free-running: zero and latch the motors this long after the owner's "
                        f"last command (default 50; at most {MAX_WATCHDOG_MS:g}, the 3.5 s "
                        "owner-loss stop, beyond which the watchdog never trips)")
    p.add_argument("--no-exact", action="store_true",
                   help="omit the float64 state supplement (behave like lab firmware)")
    p.add_argument("--no-slim", action="store_true",
                   help="lockstep: never offer the one-frame sample H2D_S64 (every host gets "
                        "the three messages; docs/mavlink.md)")
    p.add_argument("--allow-remote", action="store_true",
                   help="permit a non-loopback --listen address (udp and tcp)")
    p.add_argument("--inject", action="append", default=[], metavar="FAULT[@T]",
                   help="inject a fault: estop, drop:P, delay:MS, freeze, nan, glitch; "
                        "at T s of run time (default 0); repeatable")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of the injected datagram loss")
    p.add_argument("--duration", type=positive_number, default=None, metavar="S",
                   help="stop after S seconds of wall time (default: until Ctrl-C)")
    p.add_argument("--rt-priority", type=_rt_priority, default=None, metavar="N",
                   help="free-running: run the rig watchdog's thread at SCHED_FIFO priority N "
                        "(1-99) where the OS allows it (it says so where it does not; "
                        "default: the normal scheduler)")
    p.add_argument("--stats", type=Path, default=None, metavar="PATH.json",
                   help="write counters and free-running jitter figures here on exit")
    p.set_defaults(func=run_rig)
    return p


#: Longest rig watchdog, ms: the free-running rig's owner-loss stop (3.5 s without a message
#: from the session's owner, ``HEARTBEAT_LOSS_S`` in docs/mavlink.md, "Timing constants"). A
#: longer watchdog never trips before the owner-loss stop ends the session, so it is the
#: watchdog off (``--watchdog-ms 1e308`` was taken); up to it, a loaded lab PC whose host
#: stalls for a second or two can still be given a watchdog that trips before the session
#: ends (the tests serve with 2000 ms for that). The default is 50 ms (``RIG_WATCHDOG_S``).
MAX_WATCHDOG_MS = 3500.0


def watchdog_ms(text: str) -> float:
    """An argparse type: the rig watchdog, a finite number of ms in (0, MAX_WATCHDOG_MS]."""
    value = positive_number(text)
    if value > MAX_WATCHDOG_MS:
        raise argparse.ArgumentTypeError(
            f"must be at most {MAX_WATCHDOG_MS:g} ms, the rig's owner-loss stop (a longer "
            f"watchdog never trips: it is the watchdog off), got {text!r}")
    return value


def _rt_priority(text: str) -> int:
    """An argparse type: a SCHED_FIFO priority, an integer in [1, 99] (Linux's range)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 99], got {text!r}")
    return value


def listen_problem(uri: str) -> str | None:
    """What is wrong with ``--listen URI`` (without the URI: the caller names it), or None.

    An IPv6 literal (``udpin:[::1]:0``) is named as such (:func:`ipv6_problem`). A rig
    listens on ``tcp:`` as on ``tcpin:``: it serves."""
    from twin.hal.base import RigError
    from twin.hal.mavlink.transports import parse_uri

    problem = ipv6_problem(uri, serving=True)
    if problem is not None:
        return problem
    try:
        parse_uri(uri)
    except RigError as exc:
        said = str(exc)
        for prefix in (f"bad MAVLink URI {uri!r}: ", f"unsupported MAVLink URI {uri!r}: "):
            said = said.removeprefix(prefix)
        return f"not a MAVLink URI to serve on: {said}"
    return None


class _Refused(Exception):
    """A usage or start-up error, already explained on stderr: exit status 2."""


def run_rig(args: argparse.Namespace) -> int:
    """Execute ``heli2dof rig``; returns the exit status."""
    from twin.hal.mavlink.faults import parse_fault

    problem = listen_problem(args.listen)
    if problem is not None:   # before the twin is built: the one line names the option
        sys.stderr.write(f"heli2dof rig: error: --listen {args.listen}: {problem}\n")
        return 2
    try:
        faults = [parse_fault(f) for f in args.inject]
    except ValueError as exc:
        sys.stderr.write(f"heli2dof rig: error: --inject: {exc}\n")
        return 2
    if args.lockstep and args.rt_priority is not None:   # else ignored: no such thread
        raise CommandError(f"--rt-priority {args.rt_priority}: sets the free-running "
                           "watchdog's thread; a --lockstep rig has none")
    if args.stats is not None:   # before the session: its counters are written at its end
        check_writable(args.stats, "--stats", kind="json")
    try:
        plant, what = _open_plant(args)
        server, signing = _make_server(args, plant, faults)
    except _Refused:
        return 2
    stop = threading.Event()
    received = _stop_on_signals(stop)
    _announce(args, server, what, signing, faults)
    # everything allocated so far (the twin, the codec, numpy) leaves the collector's reach:
    # a collection then has little to stall the serving loop and the watchdog with
    gc.freeze()
    try:
        server.serve(stop, duration=args.duration)
    except KeyboardInterrupt:  # outside the main thread the handlers are not ours
        pass
    finally:
        server.close()
    _write_stats(args, server.report())
    if received:
        name = signal.Signals(received[0]).name
        sys.stderr.write(f"heli2dof rig: stopped ({name}): outputs zeroed, stats saved\n")
        return 128 + received[0]
    return 0


def _open_plant(args: argparse.Namespace) -> tuple[Any, str | None]:
    """The rig served in place of the twin (``--plant`` other than ``sim:``), opened and
    reset, and the start line's words for it; ``(None, None)`` for the twin."""
    from twin.errors import TwinError
    from twin.hal.base import RigError
    from twin.plant.params import ParameterError

    if args.plant.startswith("sim:"):
        return None, None
    if args.params is not None or args.lock is not None or args.no_backlash:
        sys.stderr.write("heli2dof rig: error: --params, --lock and --no-backlash shape the "
                         f"twin; the plant {args.plant!r} is a rig (clamp it by hand)\n")
        raise _Refused
    from twin.hal import open_rig
    from twin.hal.rig_plant import RigPlant

    try:
        plant = RigPlant(open_rig(args.plant))
        plant.reset()
    except (RigError, OSError, ValueError, TwinError, ParameterError) as exc:
        sys.stderr.write(f"heli2dof rig: error: cannot open the plant {args.plant}: "
                         f"{exc}\n")
        raise _Refused from None
    return plant, f"the {args.plant} rig ({plant.params.name}) in place of the"


def _make_server(args: argparse.Namespace, plant: Any, faults: list[Any]) -> tuple[Any, Any]:
    """The rig server on ``--listen``, and its signing state (None: unsigned)."""
    from twin.hal.base import RigError
    from twin.hal.mavlink.server import RigServer
    from twin.hal.mavlink.signing import SigningState

    params = _served_params(args) if plant is None else "paper"   # a rig states its own
    try:
        signing = None if args.signing_key_file is None else SigningState.beside(
            args.signing_key_file, link_id=1)
        server = RigServer(args.listen, params, lockstep=args.lockstep, plant=plant,
                           signing_key=None if signing is None else signing.key,
                           signing_state_file=None if signing is None else signing.state_file,
                           backlash=not args.no_backlash, watchdog_s=args.watchdog_ms * 1e-3,
                           allow_remote=args.allow_remote, exact=not args.no_exact,
                           faults=faults, seed=args.seed, lock=args.lock,
                           rt_priority=args.rt_priority, slim=not args.no_slim)
    except (RigError, OSError, ValueError) as exc:
        if plant is not None:
            plant.close()
        said = str(exc).removeprefix(f"{args.listen}: ")   # the URI once, with its option
        sys.stderr.write(f"heli2dof rig: error: --listen {args.listen}: cannot serve on it: "
                         f"{said}\n")
        raise _Refused from None
    return server, signing


def _served_params(args: argparse.Namespace) -> Any:
    """The twin's parameters, of ``--plant sim:NAME`` or ``--params`` (one of them, not two
    sets), loaded here so that a bad one is named with its option."""
    from twin.plant.params import ParameterError, resolve_params

    named = args.plant[len("sim:"):]
    if named and args.params is not None and named != args.params:
        sys.stderr.write(f"heli2dof rig: error: --plant {args.plant} and --params "
                         f"{args.params} name two parameter sets for the twin: give one\n")
        raise _Refused
    option, value = ("--plant", args.plant) if named else ("--params", args.params or "paper")
    try:
        return resolve_params(named or args.params or "paper")
    except (ParameterError, OSError, ValueError) as exc:
        said = str(exc).removeprefix(f"{value}: ")   # a file's error names it: once
        sys.stderr.write(f"heli2dof rig: error: {option} {value}: {said}\n")
        raise _Refused from None


def _stop_on_signals(stop: threading.Event) -> list[int]:
    """SIGINT, SIGTERM and SIGHUP set ``stop`` (in the main thread only); the list returned
    receives the first signal's number."""
    received: list[int] = []
    if threading.current_thread() is threading.main_thread():
        # SIGINT, SIGTERM and SIGHUP end the serve loop between messages: outputs zeroed,
        # stats and signing saved, exit 128 + signum (installed before the start line, which
        # tells others they may signal us)
        def on_signal(signum: int, frame: object) -> None:
            if not received:
                received.append(signum)
            stop.set()

        for sig in STOP_SIGNALS:
            signal.signal(sig, on_signal)
    return received


def _announce(args: argparse.Namespace, server: Any, what: str | None, signing: Any,
              faults: list[Any]) -> None:
    """The start line on stderr: what is served, where (the bound port), in which mode."""
    from twin.hal.mavlink.transports import parse_uri

    spec = parse_uri(args.listen)
    where = args.listen
    if spec.kind in ("udpin", "tcp", "tcpin"):
        host, port = server.address
        where = f"{'tcp' if spec.kind != 'udpin' else 'udpin'}:{host}:{port}"
    what = what or f"the {server.params.name}"
    sys.stderr.write(f"heli2dof rig: serving {what} twin on {where} "
                     f"({'lockstep' if args.lockstep else 'free-running'}"
                     f"{', signed' if signing else ''}"
                     f"{', faults ' + ' '.join(f.spec() for f in faults) if faults else ''})"
                     "; Ctrl-C to stop\n")
    sys.stderr.flush()


def _write_stats(args: argparse.Namespace, report: dict[str, Any]) -> None:
    """The server's counters: logged, on stdout and in ``--stats``."""
    text = json.dumps(report, indent=2)
    log.info("rig stats: %s", text)
    if args.stats is not None:
        args.stats.parent.mkdir(parents=True, exist_ok=True)
        write_output(args.stats, text + "\n", "--stats")   # whole, or the earlier kept
    sys.stdout.write(text + "\n")
