"""How every ``heli2dof`` command parses and checks its arguments, and reports bad ones.

One convention for the whole CLI:

* a bad argument ends in one line, ``heli2dof <command>: error: <what>``, and exit
  status 2 (:class:`Parser`; :class:`CommandError` for checks made after parsing);
* ``--help`` shows every option's default (:class:`HelpFormatter`) and plain text, not
  reStructuredText (:func:`plain`);
* values are checked before anything runs: :func:`finite_float`,
  :func:`positive_number`, :func:`check_writable` (an output file can be written, and
  replaces only an earlier output of its kind).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["USAGE_ERROR", "CommandError", "StdoutError", "GuardedStdout",
           "Parser", "HelpFormatter", "plain", "non_negative_int",
           "positive_int",
           "positive_number", "finite_float", "check_writable", "write_output",
           "controller_spec",
           "batched_controller_spec", "CONTROLLER_METAVAR", "controller_help"]

#: What ``--controller`` takes: a built-in name, an installed plugin or an import path.
CONTROLLER_METAVAR = "NAME|package.module:Class"

#: Exit status of every expected failure: a bad argument, file, URI or value.
USAGE_ERROR = 2


def controller_spec(text: str) -> str:
    """An argparse type: a controller name that resolves (a built-in law, an installed
    plugin's entry point, or ``package.module:Class``); the plugin is imported and checked
    here, so that a bad one is one ``error:`` line naming the path and what is missing."""
    from controllers.registry import controller_entry

    try:
        controller_entry(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def batched_controller_spec(text: str) -> str:
    """:func:`controller_spec` for ``sweep`` and ``tune``: a law with a batched form (every
    plugin has one, :class:`controllers.plugins.EachRig` at least)."""
    from controllers.registry import REGISTRY, controller_entry

    controller_spec(text)
    if controller_entry(text).batch is None:
        able = ", ".join(n for n, e in REGISTRY.items() if e.batch is not None)
        raise argparse.ArgumentTypeError(f"{text} has no batched form (built-in laws that "
                                         f"have one: {able}; or a plugin law)")
    return text


def controller_help(prefix: str = "control law") -> str:
    """``--controller`` help: the built-in laws, the installed plugins, the import path."""
    from controllers.plugins import ENTRY_POINT_GROUP
    from controllers.registry import REGISTRY

    return (f"{prefix}: " + "; ".join(f"{e.name}: {e.summary}" for e in REGISTRY.values())
            + f"; or a plugin law: package.module:Class, or the name of an installed entry "
              f"point of the group {ENTRY_POINT_GROUP} (docs/extending.md)")


class CommandError(Exception):
    """An expected failure of a command: printed as one ``error:`` line, exit status 2.

    The message names what was wrong: the option, file, field, URI or value.
    """


class StdoutError(CommandError):
    """Standard output could not be written (a full disk: ``> /dev/full``; a file past its
    size limit): said as such, for an ``OSError`` without a file name reads as the input's."""


class GuardedStdout:
    """``sys.stdout`` during a command: a write or flush that fails with an ``OSError``
    raises :class:`StdoutError` ("cannot write to stdout: ..."); a reader that left
    (``BrokenPipeError``) is passed on as it is. Everything else is the stream's own."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.failed = False     #: a write or flush failed (the exit's flush would fail too)

    def _fail(self, exc: OSError) -> StdoutError:
        self.failed = True
        return StdoutError(f"cannot write to stdout: {exc.strerror or exc}")

    def write(self, text: str) -> int:
        """Write ``text`` to the stream."""
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise self._fail(exc) from None

    def flush(self) -> None:
        """Flush the stream."""
        try:
            self.stream.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise self._fail(exc) from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks and appends ``(default: X)`` to every option
    that has a default worth showing (not None, not False, not already in the help)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False
                or default is argparse.SUPPRESS or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line on stderr.

    argparse prints the whole usage block before ``prog: error: ...``; with two dozen
    options that buries the one line that matters. Here the line stands alone and points
    at ``--help``.
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        sys.exit(USAGE_ERROR)


_RST_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|obj):`~?([^`]+)`")


def plain(doc: str | None) -> str:
    """A module docstring as plain help text: no ``literal`` quotes, roles, ``::`` or
    section underlines."""
    text = _RST_ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1], doc or "")
    text = text.replace("``", "")
    lines = []
    for line in text.splitlines():
        if line.strip() and set(line.strip()) <= set("-=~") and lines:
            if not lines[-1].rstrip().endswith(":"):  # a section underline: a heading
                lines[-1] = lines[-1].rstrip() + ":"
            continue
        if line.rstrip().endswith("::"):
            line = line.rstrip()[:-1]
        lines.append(line)
    return "\n".join(lines).strip() + "\n"


#: The MAVLink URI kinds whose rest is HOST:PORT (``udp:`` is ``udpin:``).
NETWORK_URI_KINDS = ("udpin", "udpout", "udp", "tcpin", "tcp")


def ipv6_problem(uri: str, *, serving: bool = False) -> str | None:
    """Why a MAVLink ``uri`` with an IPv6 literal (``udpout:[::1]:14550``) cannot be used,
    or None: the transports open IPv4 sockets, and such a URI read "cannot resolve
    '[::1]'". The message names an IPv4 spelling of the same port (``serving``: the rig's
    ``--listen``, where ``tcp:`` listens too)."""
    kind, sep, rest = uri.partition(":")
    if not (sep and kind in NETWORK_URI_KINDS and (rest.startswith("[") or rest.count(":") > 1)):
        return None
    listens = kind in ("udpin", "udp", "tcpin") or (serving and kind == "tcp")
    where = ("127.0.0.1 (this machine) or 0.0.0.0 with --allow-remote (every interface)"
             if listens else "the other end's IPv4 address or name")
    port = rest.rpartition(":")[2].split("?")[0] or "PORT"
    return (f"an IPv6 address; the MAVLink transports are IPv4 only: use {where}, e.g. "
            f"{'udpin' if kind == 'udp' else kind}:127.0.0.1:{port}")


def finite_float(text: str) -> float:
    """An argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


#: The URL schemes of a running rerun viewer (``--connect``), as rerun's gRPC sink takes them.
VIEWER_SCHEMES = ("rerun", "rerun+http", "rerun+https")


def viewer_address(text: str) -> str:
    """An argparse type: a running viewer's address, ``rerun+http://HOST:PORT/proxy``
    (port 1-65535), checked here rather than by rerun's sink mid-start."""
    import urllib.parse

    url = urllib.parse.urlsplit(text)
    if url.scheme not in VIEWER_SCHEMES or not url.hostname:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a viewer address: expected rerun+http://HOST:PORT/proxy "
            f"(scheme {', '.join(s + '://' for s in VIEWER_SCHEMES)})")
    digits = url.netloc.rpartition(":")[2] if ":" in url.netloc else ""
    if digits and not digits.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: port {digits!r} is not a number")
    if digits and not 0 < int(digits) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: port {int(digits)} is out of range "
                                         "(1-65535)")
    return text


def _int_at_least(text: str, low: int) -> int:
    """``text`` as an integer >= ``low``, else argparse's type error naming the bound."""
    try:
        value = int(text)
    except ValueError:
        value = low - 1
    if value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0 (a count, a seed)."""
    return _int_at_least(text, 0)


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (a number of episodes, of periods)."""
    return _int_at_least(text, 1)


def positive_number(text: str) -> float:
    """An argparse type: a finite number > 0 (a duration, a period, a timeout)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


#: The kinds of file a command writes (``check_writable(kind=...)``): what it is called, and
#: a test of an existing file's first bytes that it is one, so that an output replaces an
#: earlier output of its kind and never another file (``--rrd rig.toml`` from tab
#: completion, ``--export rig_log.csv``, ``--summary run.rrd``).
OUTPUT_KINDS: dict[str, tuple[str, Callable[[bytes], bool]]] = {
    "rrd": ("rerun recording", lambda head: head.startswith(b"RRF")),   # rerun's FourCC
    "json": ("JSON summary", lambda head: head.lstrip().startswith(b"{")),
    "csv": ("heli2dof export", lambda head: head.startswith(b'"step","time_s"')),
    "parquet": ("Parquet export", lambda head: head.startswith(b"PAR1")),
    "zip": ("zip file", lambda head: head.startswith(b"PK")),   # a saved policy
}


def _check_kind(path: Path, what: str, kind: str) -> None:
    """Refuse to overwrite an existing, non-empty file that is not of ``kind``."""
    name, test = OUTPUT_KINDS[kind]
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError:
        return                  # the write check below names why it cannot be written
    if head and not test(head):
        raise CommandError(f"{what} {path}: exists and is not a {name} ({_what_it_is(head)}):"
                           " refusing to overwrite it; remove it or write elsewhere")


def _what_it_is(head: bytes) -> str:
    """What a file's first bytes show it is, in a few words."""
    known = next((name for name, test in OUTPUT_KINDS.values() if test(head)), None)
    if known is not None:
        return f"it is a {known}"
    text = head.decode("utf-8", errors="replace").splitlines()[0][:20] if head.strip() else ""
    return f"it begins {text!r}" if text.isprintable() and "\ufffd" not in text else \
        "it holds binary data"


#: Most control steps a run may count: float64 counts every integer up to 2**53 exactly
#: (--duration 1e308 made int(round(inf)) an internal error).
MAX_RUN_STEPS = 2**53


def run_steps(duration: float, period: float) -> int:
    """The control steps of a ``--duration`` of ``duration`` s at ``period`` s; raises
    :class:`CommandError` naming the option beyond :data:`MAX_RUN_STEPS`."""
    steps = duration / period
    if not steps <= MAX_RUN_STEPS:      # inf (1e308 / 1e-3) included
        raise CommandError(f"--duration {duration:g} s is {steps:.3g} control steps at "
                           f"{1 / period:g} Hz: more than a run can count (at most 2**53)")
    return int(round(steps))


def check_writable(path: Path, what: str, *, kind: str | None = None) -> Path:
    """Check, before a run, that ``path`` can be written (its folder is created).

    The check writes: an existing file is opened for appending, a new one is created and
    removed again (permission bits alone say nothing for root or on read-only mounts).
    With ``kind`` (a key of :data:`OUTPUT_KINDS`), an existing non-empty file must be of
    that kind: an output replaces an earlier output, never another file.

    Raises
    ------
    CommandError
        Naming ``what`` (the option) and the path, if the folder cannot be created, the
        path is a folder, the file cannot be written or is of another kind.
    """
    path = Path(path)
    if path.is_dir():
        raise CommandError(f"{what} {path}: is a folder, expected a file path")
    if kind is not None and path.is_file():
        _check_kind(path, what, kind)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            with open(path, "ab"):
                pass
        else:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            os.unlink(path)
    except OSError as exc:
        blocker = next((a for a in path.parents if a.exists() and not a.is_dir()), None)
        why = (f"{blocker} is a file, not a folder" if blocker is not None
               else exc.strerror or str(exc))
        raise CommandError(f"{what} {path}: cannot write there: {why}") from None
    return path


def write_output(path: Path, text: str, what: str) -> Path:
    """Write ``text`` to the file ``path`` whole or not at all, and return ``path``.

    A regular file (or a new one) is written into a temporary file beside it, then renamed
    over it: a write that fails (a full disk, a file size limit) leaves the earlier file as
    it was, not truncated. A symlink is followed; a device or pipe (``/dev/stdout``) is
    written directly.

    Raises
    ------
    CommandError
        Naming ``what`` (the option), the path and why, if it cannot be written.
    """
    path = Path(path)
    target = path.resolve()
    try:
        if target.exists() and not target.is_file():    # /dev/stdout, a named pipe
            target.write_text(text)
            return path
        mode = target.stat().st_mode & 0o7777 if target.exists() else None
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                   suffix=".part")
    except OSError as exc:
        raise CommandError(f"{what} {path}: cannot write it: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        if mode is None:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise CommandError(f"{what} {path}: cannot write it: {exc.strerror or exc} (an "
                           "earlier file there is left as it was)") from None
    except BaseException:   # Ctrl-C, an encoding error: no temporary file left behind
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def check_writable_dir(path: Path, what: str) -> Path:
    """Check, before a run, that files can be written in the folder ``path`` (created with
    its parents if missing: a command would create it anyway).

    The check writes and removes a probe file (permission bits alone say nothing for root or
    on read-only mounts). For a command with several outputs, call this and
    :func:`check_writable` for each of them before the work starts.

    Raises
    ------
    CommandError
        Naming ``what`` (the option) and the folder, if it is a file, cannot be created, or
        cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise CommandError(f"{what} {path}: is a file, expected a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".heli2dof-write-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        blocker = next((a for a in [path, *path.parents] if a.exists() and not a.is_dir()),
                       None)
        why = (f"{blocker} is a file, not a folder" if blocker is not None
               else exc.strerror or str(exc))
        raise CommandError(f"{what} {path}: cannot write there: {why}") from None
    return path
