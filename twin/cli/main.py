"""``heli2dof`` command line: simulate, replay and serve the 2-DOF helicopter twin.

Exit statuses (every command):

  0    done (a run completed)
  1    a run stopped early: constraint breach, controller or rig fault
  2    an expected failure: bad argument, file, parameter set, rig URI, unreachable rig,
       unreadable recording (one line "heli2dof COMMAND: error: ...")
  70   an internal error (a bug; --debug shows the traceback)
  128+N  stopped by signal N: 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP; the rig is
       disarmed, the summary printed and written, the recording closed; 141: the output's
       reader left (heli2dof ... | head), quietly
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import traceback
import warnings
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import twin
from twin.cli.parsing import (
    USAGE_ERROR,
    CommandError,
    GuardedStdout,
    HelpFormatter,
    Parser,
    StdoutError,
    plain,
)
from twin.cli.stop_signals import exit_status, stop_on_signals

__all__ = ["main", "build_parser", "COMMANDS", "expected_errors", "INTERNAL_ERROR"]

#: Exit status of an unexpected exception (sysexits.h EX_SOFTWARE).
INTERNAL_ERROR = 70
#: The status of a command whose output's reader left (``| head``): 128 + SIGPIPE, as a
#: shell reports a program that SIGPIPE ended.
READER_LEFT = 128 + 13


@dataclass(frozen=True)
class Command:
    """A ``heli2dof`` command: the module whose ``add_parser`` registers it, the one-line
    help of the command list (the module's own, which a test holds equal), and the options
    that open the viewer's window (refused at once on a machine without a display)."""

    module: str
    help: str
    window: tuple[str, ...] = ()
    headless: str = ""      # what to do instead on a machine without a display


#: Every command. A command's module is imported only when that command runs, so that
#: ``heli2dof --version`` and ``--help`` import no MuJoCo, rerun, scipy or pymavlink
#: (tests/test_cli_start.py guards it). A new command adds one row here.
COMMANDS: dict[str, Command] = {
    "simulate": Command("twin.cli.simulate", "run a controller on the twin or a rig",
                        window=("--spawn",),
                        headless="write the recording and serve it to a browser with "
                                 "`heli2dof replay RUN.rrd --web`, or stream to a viewer on "
                                 "another machine with --connect ADDR"),
    "replay": Command("twin.cli.replay", "view, export, re-simulate or re-control a recording",
                      window=("--spawn",),
                      headless="serve the result to a browser with --web instead"),
    "rig": Command("twin.cli.rig", "serve the twin as a MAVLink rig"),
    "sweep": Command("twin.cli.sweep", "Monte Carlo robustness sweep over drawn rigs"),
    "tune": Command("twin.cli.sweep",
                    "constrained gain tuning over a parameter spread (Optuna)"),
    "presets": Command("twin.cli.presets", "list the parameter presets, or print one as TOML"),
    "calibrate": Command("twin.cli.calibrate", "fit the twin's parameters to a rig's logs"),
    "check-rig": Command("twin.cli.check_rig",
                         "day-one bring-up of a rig: encoders, motors, signs"),
    "validate": Command("twin.cli.validate",
                        "re-run a rig's closed-loop log on the twin and compare"),
}


def expected_errors() -> tuple[type[BaseException], ...]:
    """The typed errors a user can cause; each is printed as one ``error:`` line.

    Imported when an error is being handled, not at start-up.
    """
    from controllers.errors import ControllerError
    from twin.errors import RecordingError, TwinError
    from twin.hal.base import RigError
    from twin.plant.params import ParameterError

    return (CommandError, ParameterError, RigError, RecordingError, TwinError,
            ControllerError, OSError)


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per command.

    ``commands`` names the commands whose full parsers are built (their modules imported);
    the others get a stub that only lists them. ``None`` builds every command in full.
    """
    parser = Parser(prog="heli2dof", description=plain(__doc__))
    parser.add_argument("--version", action="version",
                        version=f"heli2dof {twin.__version__}",
                        help="print the version and exit")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (for bug reports)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    full = set(COMMANDS) if commands is None else set(commands)
    modules = dict.fromkeys(c.module for name, c in COMMANDS.items() if name in full)
    for module in modules:          # a module may register several commands (sweep, tune)
        importlib.import_module(module).add_parser(sub)
    for name, command in COMMANDS.items():
        if name not in sub.choices:
            sub.add_parser(name, help=command.help, add_help=False)
    for command in sub.choices.values():  # one look for every command's help:
        command.description = plain(command.description)   # plain text,
        command.formatter_class = HelpFormatter             # defaults shown
    return parser


def _check_display(command: str, argv: Sequence[str]) -> None:
    """Refuse an option that opens the viewer's window where none can open, before the
    command's module (and MuJoCo, rerun) is imported: over SSH the viewer would otherwise
    retry its connection for 20 s and the run fail with a gRPC error."""
    from twin.display import NO_DISPLAY, has_display

    opts = COMMANDS[command].window
    given = next((a.split("=", 1)[0] for a in argv if a.split("=", 1)[0] in opts), None)
    if given is not None and not has_display():
        raise CommandError(f"{given} opens the rerun viewer's window and there is "
                           f"{NO_DISPLAY}: {COMMANDS[command].headless}")


def _named_command(argv: Sequence[str]) -> str | None:
    """The command ``argv`` names: its first word that is not an option (the top-level
    options take no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``heli2dof`` console script; returns the exit status.

    Every command runs inside one error path: a typed, expected error prints
    ``heli2dof <command>: error: <message>`` and returns 2; SIGINT, SIGTERM and SIGHUP
    stop the command through its Ctrl-C path and return ``128 + signum``; anything else is
    a bug, reported in one line (the traceback with ``--debug``) with status 70. Standard
    output that cannot be written (``> /dev/full``) is "cannot write to stdout", status 2.
    """
    real = sys.stdout
    guarded = GuardedStdout(real) if real is not None else None
    if guarded is not None:
        sys.stdout = guarded
    try:
        return _main(argv)
    except StdoutError as exc:      # --help or --version, before any command runs
        command = _named_command(sys.argv[1:] if argv is None else list(argv))
        prog = f"heli2dof {command}" if command in COMMANDS else "heli2dof"
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return USAGE_ERROR
    finally:
        if guarded is not None:
            if sys.stdout is guarded:
                sys.stdout = real
            if guarded.failed:
                _drop_stdout(real)


def _drop_stdout(stream: Any) -> None:
    """Point a standard output that failed at the null device, so that the interpreter's
    flush at exit does not fail again on what it still holds (and print a traceback)."""
    import os

    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):   # not a real file (pytest's capture)
        return
    os.dup2(os.open(os.devnull, os.O_WRONLY), fd)


def _main(argv: Sequence[str] | None) -> int:
    """:func:`main` inside standard output's guard."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _named_command(argv)
    if command in COMMANDS:
        try:
            _check_display(command, argv)
        except CommandError as exc:
            print(f"heli2dof {command}: error: {exc}", file=sys.stderr)
            return USAGE_ERROR
    parser = build_parser([command] if command in COMMANDS else [])
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the command, as its own errors do
        commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        commands.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    prog = f"heli2dof {args.command}"
    with stop_on_signals() as guard, warnings.catch_warnings():
        warnings.showwarning = _one_line_warnings(prog, warnings.showwarning)
        args.stop_guard = guard
        try:
            status = int(args.func(args) or 0)
            sys.stdout.flush()      # a full disk is this command's error, not the exit's
            # a command that stopped cleanly on a stop signal still says so in its status
            return guard.status(status) if status == 0 else status
        except KeyboardInterrupt as exc:  # a stop signal outside a run's own Ctrl-C path
            guard.hold()
            print(f"{prog}: stopped ({exc or 'SIGINT'})", file=sys.stderr)
            return exit_status(exc) or 130
        except BrokenPipeError:
            guard.hold()
            if _stdout_closed():   # `heli2dof ... | head`: the reader left, not an error
                return READER_LEFT
            raise
        except expected_errors() as exc:  # evaluated only when an error propagates
            guard.hold()
            if args.debug:
                traceback.print_exc()
            print(f"{prog}: error: {_message(exc)}", file=sys.stderr)
            return guard.status(USAGE_ERROR)
        except Exception as exc:  # noqa: BLE001  the CLI's last resort: any other error is
            guard.hold()            # a bug, reported in one line with exit 70 (--debug: where)
            if args.debug:
                traceback.print_exc()
            stop = _stop_behind(exc)
            if stop is not None:    # a stop signal that an import turned into ImportError
                print(f"{prog}: stopped ({stop or 'SIGINT'})", file=sys.stderr)
                return exit_status(stop) or 130
            print(f"{prog}: internal error: {type(exc).__name__}: {exc} (a bug: please "
                  f"report it with the output of `heli2dof --debug {args.command} ...`)",
                  file=sys.stderr)
            return guard.status(INTERNAL_ERROR)


def _stop_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The stop signal (Ctrl-C, SIGTERM, SIGHUP) that caused ``exc``, if any: a signal that
    arrives while a C extension initialises (``import mujoco``, ``import scipy``) ends as
    ``ImportError: initialization failed`` raised from it, which is a stop, not a bug."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _stdout_closed() -> bool:
    """True if standard output's reader has gone (a pipe into ``head`` that ended); stdout
    then points at the null device, so that Python's exit flush does not fail again."""
    import os
    import select

    try:
        fd = sys.stdout.fileno()
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        closed = any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):   # no poll (Windows), no real stdout
        return False
    if closed:
        os.dup2(os.open(os.devnull, os.O_WRONLY), fd)
    return closed


def _one_line_warnings(prog: str, default: Any) -> Any:
    """``warnings.showwarning`` that prints the project's own warnings (a parameter file's
    plausibility) as ``heli2dof COMMAND: warning: ...``, and the others as Python does."""
    from twin.plant.plausibility import ParameterWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, ParameterWarning):
            print(f"{prog}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)
    return show


def _message(exc: BaseException) -> str:
    """One line for ``exc``: its message, with the file an OSError names."""
    if isinstance(exc, OSError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror}"
    text = str(exc).strip() or type(exc).__name__
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


if __name__ == "__main__":
    sys.exit(main())
