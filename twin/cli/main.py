"""``heli2dof`` command line: simulate, replay and serve the 2-DOF helicopter twin.

Exit statuses (every command):

  0    done (a run completed)
  1    a run stopped early: constraint breach, controller or rig fault
  2    an expected failure: bad argument, file, parameter set, rig URI, unreachable rig,
       unreadable recording (one line "heli2dof COMMAND: error: ...")
  70   an internal error (a bug; --debug shows the traceback)
  128+N  stopped by signal N: 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP; the rig is
       disarmed, the summary printed and written, the recording closed
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback
from collections.abc import Sequence

import twin
from twin.cli.parsing import USAGE_ERROR, CommandError, HelpFormatter, Parser, plain
from twin.cli.stop_signals import exit_status, stop_on_signals

__all__ = ["main", "build_parser", "EXPECTED_ERRORS", "INTERNAL_ERROR"]

#: Exit status of an unexpected exception (sysexits.h EX_SOFTWARE).
INTERNAL_ERROR = 70


def _expected_errors() -> tuple[type[BaseException], ...]:
    """The typed errors a user can cause; each is printed as one ``error:`` line."""
    from controllers.errors import ControllerError
    from twin.errors import RecordingError, TwinError
    from twin.hal.base import RigError
    from twin.plant.params import ParameterError

    return (CommandError, ParameterError, RigError, RecordingError, TwinError,
            ControllerError, OSError)


EXPECTED_ERRORS = _expected_errors()


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per command."""
    from twin.cli import calibrate, presets, replay, rig, simulate

    parser = Parser(prog="heli2dof", description=plain(__doc__))
    parser.add_argument("--version", action="version",
                        version=f"heli2dof {twin.__version__}",
                        help="print the version and exit")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (for bug reports)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from twin.cli import sweep

    for module in (simulate, replay, rig, sweep, presets, calibrate):
        module.add_parser(sub)
    for command in sub.choices.values():  # one look for every command's help:
        command.description = plain(command.description)   # plain text,
        command.formatter_class = HelpFormatter             # defaults shown
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``heli2dof`` console script; returns the exit status.

    Every command runs inside one error path: a typed, expected error prints
    ``heli2dof <command>: error: <message>`` and returns 2; SIGINT, SIGTERM and SIGHUP
    stop the command through its Ctrl-C path and return ``128 + signum``; anything else is
    a bug, reported in one line (the traceback with ``--debug``) with status 70.
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the command, as its own errors do
        commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        commands.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    prog = f"heli2dof {args.command}"
    with stop_on_signals() as guard:
        args.stop_guard = guard
        try:
            status = int(args.func(args) or 0)
            # a command that stopped cleanly on a stop signal still says so in its status
            return guard.status(status) if status == 0 else status
        except KeyboardInterrupt as exc:  # a stop signal outside a run's own Ctrl-C path
            guard.hold()
            print(f"{prog}: stopped ({exc or 'SIGINT'})", file=sys.stderr)
            return exit_status(exc) or 130
        except EXPECTED_ERRORS as exc:
            guard.hold()
            if args.debug:
                traceback.print_exc()
            print(f"{prog}: error: {_message(exc)}", file=sys.stderr)
            return guard.status(USAGE_ERROR)
        except Exception as exc:
            guard.hold()
            if args.debug:
                traceback.print_exc()
            print(f"{prog}: internal error: {type(exc).__name__}: {exc} (a bug: please "
                  f"report it with the output of `heli2dof --debug {args.command} ...`)",
                  file=sys.stderr)
            return guard.status(INTERNAL_ERROR)


def _message(exc: BaseException) -> str:
    """One line for ``exc``: its message, with the file an OSError names."""
    if isinstance(exc, OSError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror}"
    text = str(exc).strip() or type(exc).__name__
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


if __name__ == "__main__":
    sys.exit(main())
