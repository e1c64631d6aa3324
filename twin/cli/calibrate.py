"""``heli2dof calibrate``: fit the twin's parameters to a rig's logs (output error).

Examples
--------
A pitch experiment with yaw locked and a yaw experiment with pitch locked, recorded with
``heli2dof simulate --controller excitation --rig URI --lock ...``, fitted jointly::

    heli2dof calibrate pitch.rrd yaw.rrd --params quanser-heli --out my-rig.toml \\
        --report calib/ --summary calib/summary.json

A Quanser AERO pitch step logged to CSV (SI units)::

    heli2dof calibrate step.csv --params paper --lock yaw \\
        --columns time=time,Vp=pitch_voltage,theta=pitch_angle --out aero.toml

What the lab measured, with its uncertainty (held at that value; the uncertainty enters
every fitted parameter's budget)::

    heli2dof calibrate pitch.rrd yaw.rrd --params quanser-heli --out my-rig.toml \\
        --reference m=1.3872:0.5% --reference L=0.186:1mm --reference Jp=0.0384:2%

By default the fit takes the parameters the logs identify (given lock and excitation) and
holds the others at the base values; ``--fit`` names the set instead. See
docs/calibration.md.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli.parsing import (
    CommandError,
    check_writable,
    check_writable_dir,
    positive_int,
    write_output,
)
from twin.plant.model_builder import LOCKS
from twin.plant.params import PRESET_NAMES

__all__ = ["add_parser", "run_calibrate"]

PROG = "heli2dof calibrate"
#: How far past the base's pitch stops a logged angle may go before they are widened, deg.
STOP_SLACK_DEG = 3.0
#: Most starting points of a fit (``--starts``). Each is a coarse fit of its own (seconds on
#: an ideal base, about a minute on a physical one), and all are drawn before the first runs:
#: ``--starts 1000000000`` drew a billion parameter vectors (over 100 GB) and printed nothing.
MAX_STARTS = 256


def _starts(text: str) -> int:
    """An argparse type: the number of starts, 1 to :data:`MAX_STARTS` (``1e9`` is named as
    too many, not as not an integer)."""
    try:
        number = float(text)
    except ValueError:
        number = 0.0
    if number > MAX_STARTS:
        raise argparse.ArgumentTypeError(
            f"must be at most {MAX_STARTS} (each start is a coarse fit of its own, seconds "
            f"to a minute: {MAX_STARTS} are hours of work), got {text!r}")
    return positive_int(text)


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``calibrate`` command."""
    p = sub.add_parser("calibrate", help="fit the twin's parameters to a rig's logs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG",
                   help="experiment logs: .rrd (this project), .csv or .mat (with --columns)")
    p.add_argument("--params", required=True, metavar="PRESET|FILE.toml",
                   help=f"base parameters: {', '.join(PRESET_NAMES)} or a TOML file")
    p.add_argument("--lock", default=None, metavar="AXIS[,AXIS...]",
                   help=f"axis locked in the experiments ({', '.join(LOCKS)}; .rrd logs record "
                        "it); a comma list gives one per log, 'none' for both free")
    p.add_argument("--fit", default=None, metavar="NAME,...",
                   help="parameters to fit, overriding the identifiability analysis")
    p.add_argument("--columns", default=None, metavar="MAP", action="append",
                   help="CSV/MAT columns: time=COL,Vp=COL,Vy=COL,theta=COL,psi=COL and the "
                        "rotor speeds wp=COL,wy=COL of a physical rig (s, V, rad, rad/s; "
                        "MAT: row indices); each COL may be [-]NAME[:UNIT][@OFFSET], the "
                        "OFFSET in SI (rad) even for a :deg column; give it once for every "
                        "log, or once per log")
    p.add_argument("--reference", action="append", default=None,
                   metavar="NAME=VALUE[:UNCERTAINTY]",
                   help="a value the lab measured (SI), held, its uncertainty in every budget: "
                        "m=1.075:0.5%%, L=0.186:1mm, Jp=0.0219:2%% (repeat; default "
                        "uncertainty by kind: mass 0.5 %%, length 1 mm, inertia 5 %%; "
                        "docs/calibration.md)")
    p.add_argument("--start", default="0", metavar="S[,S...]",
                   help="fit each log from S seconds on (cut a hand-held start); the initial "
                        "rates are estimated from the angles there; a comma list gives one "
                        "per log")
    p.add_argument("--holdout", type=_fraction, default=0.0, metavar="FRACTION",
                   help="tail of each log kept out of the fit and scored separately, in "
                        "[0, 1)")
    p.add_argument("--out", type=Path, default=None, metavar="FITTED.toml",
                   help="fitted parameter file (loads in Twin, simulate and rig)")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="write figures, report.md and re-simulation .rrd files here")
    p.add_argument("--summary", type=Path, default=None, metavar="PATH.json",
                   help="write the summary JSON here (default: none)")
    p.add_argument("--starts", type=_starts, default=None,
                   help="starting points of the fit (4; 1 on a physical base, whose twin "
                        f"steps in Python), at most {MAX_STARTS}")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the starting points (an integer in 0..2**63 - 1)")
    p.add_argument("--no-backlash", action="store_true", help="fit a twin without gear slack")
    p.add_argument("--score-only", action="store_true",
                   help="fit nothing: re-simulate each log on --params and print its fit per "
                        "axis (and rotor speed); --out is not written")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run_calibrate)
    return p


def _lock(text: str) -> str | None:
    text = text.strip()
    if text in ("", "none"):
        return None
    if text not in LOCKS:
        raise ValueError(f"--lock: {text!r} is not one of {', '.join(LOCKS)} or none")
    return text


def _seed(text: str) -> int:
    """An argparse type: the seed of the starting points (:func:`~twin.calibration.fit.
    check_seed`'s range, checked before the logs are read)."""
    from twin.calibration.fit import SEED_MAX

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..2**63 - 1, got "
                                         f"{text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in 0..2**63 - 1, got {text!r}")
    return value


def _fraction(text: str) -> float:
    """An argparse type: a fraction in [0, 1) (``nan`` was taken, and ignored by
    ``--score-only``)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction in [0, 1), got {text!r}")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"--start: {text!r} is not a number of seconds") from None
    if not value >= 0.0:
        raise ValueError(f"--start must be >= 0 s, got {text!r}")
    return value


def _per_log(text: str | None, n: int, flag: str, convert):
    """One value for every log, or a comma list with one per log."""
    if text is None:
        return [None] * n
    parts = text.split(",")
    if len(parts) == 1:
        return [convert(parts[0])] * n
    if len(parts) != n:
        raise ValueError(f"{flag}: {len(parts)} values for {n} logs (give one, or one per log)")
    return [convert(p) for p in parts]


def _error(message: str) -> int:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    return 2


def run_calibrate(args: argparse.Namespace) -> int:
    """Execute ``heli2dof calibrate``; returns the exit status."""
    from twin.calibration.calibrate import calibrate
    from twin.calibration.logs import LogError, lock_hint, sign_hint
    from twin.plant.params import ParameterError

    made = None   # the --report folder, where this run makes it (removed if left empty)
    try:
        base, logs, fit, references, moves = _inputs(args)
        if args.report is not None and not args.report.exists():
            made = args.report
        _check_outputs(args)  # every output is writable before the fit (minutes of work)
        for full, lg, start in moves:
            _check_moves(full, lg, start)
            if args.holdout and not args.score_only:
                _check_holdout(lg, args.holdout)
    except (LogError, ParameterError, ValueError, CommandError) as exc:
        _drop_if_empty(made)
        return _error(str(exc))
    progress = functools.partial(_progress, args.quiet)
    base = _stops_for(base, logs, progress)
    for lg in logs:   # a scored log too: the score is read as the fit's
        for hint in (sign_hint(lg, base), lock_hint(lg)):
            if hint is not None:
                sys.stderr.write(f"{PROG}: warning: {hint}\n")
    if args.score_only:
        return _score_only(base, logs, args)
    try:
        cal = calibrate(logs, base, backlash=not args.no_backlash, fit=fit,
                        holdout=args.holdout, starts=args.starts, seed=args.seed,
                        name=args.out.stem, references=references, progress=progress)
    except (ValueError, ParameterError) as exc:
        _drop_if_empty(made)
        return _error(str(exc))
    except KeyboardInterrupt:   # Ctrl-C, SIGTERM, SIGHUP: main() prints the stop, exits 128+N
        _drop_if_empty(made)
        sys.stderr.write(f"{PROG}: interrupted during the fit: nothing written (the "
                         f"fitted file{', the summary' if args.summary else ''}"
                         f"{' and the report' if args.report else ''} are written when it "
                         "ends; an earlier one is left as it was)\n")
        raise
    try:
        summary, written = _write_outputs(cal, args)
    except CommandError as exc:    # the option, the file and why; an earlier one kept
        return _error(str(exc))
    except OSError as exc:
        return _error(f"cannot write output: {exc}")
    _print(summary, cal, args, written)
    return 0


#: The angle role each lock clamps (its column is not read).
_LOCKED_ANGLE = {"yaw": "psi", "pitch": "theta"}


def _check_lock_keeps_an_angle(path: Path, cols: dict[str, str], lock: str | None) -> None:
    """``ValueError`` where ``--columns`` maps only the angle ``--lock`` clamps: ``--lock
    yaw`` on the yaw pulse (``psi=yaw_angle``) read "no measured angle: column for role
    'theta' is missing", as if the map lacked a column rather than the lock being the
    wrong axis."""
    if lock is None or not cols:
        return
    locked = _LOCKED_ANGLE.get(lock)
    free = next(r for r in ("theta", "psi") if r != locked)
    if locked in cols and free not in cols:
        other = next(k for k, v in _LOCKED_ANGLE.items() if v == free)
        raise ValueError(f"{path}: --lock {lock} clamps {lock}, whose angle is the only one "
                         f"--columns maps ({locked}={cols[locked]}): nothing measured is left "
                         f"to fit; a {lock}-only log is fitted with --lock {other} (or no "
                         "--lock, if the other axis was free)")


def _drop_if_empty(folder: Path | None) -> None:
    """Remove ``folder`` (the ``--report`` folder this run made) if nothing is in it."""
    if folder is not None:
        with contextlib.suppress(OSError):
            folder.rmdir()   # only an empty folder: anything in it stays


def _inputs(args: argparse.Namespace) -> tuple:
    """The base (with the references), the logs (each from its start), the names to fit,
    the references of ``args`` and ``(whole log, log, start)`` for :func:`_check_moves`;
    raises ``LogError``, ``ParameterError`` or
    ``ValueError`` on a bad one. Sets ``args.starts``'s default (1 on a physical base)."""
    from twin.calibration.logs import MIN_DURATION_S, parse_columns, read_log
    from twin.calibration.references import parse_references
    from twin.plant.params import ParameterError, load_params

    try:
        base = load_params(args.params)
    except ParameterError as exc:
        raise ValueError(f"--params: {exc}") from None
    maps = args.columns or [None]
    if len(maps) not in (1, len(args.logs)):
        raise ValueError(f"--columns given {len(maps)} times for {len(args.logs)} logs "
                         "(give it once, or once per log)")
    columns = [parse_columns(m) for m in maps] * (len(args.logs) if len(maps) == 1 else 1)
    fit = None if args.fit is None else [n.strip() for n in args.fit.split(",") if n.strip()]
    if fit is not None and not fit:
        raise ValueError(f"--fit {args.fit!r}: names no parameter (e.g. --fit Jp,Dp,Kpp)")
    twice = next((n for i, n in enumerate(fit or []) if n in fit[:i]), None)
    if twice is not None:
        raise ValueError(f"--fit {args.fit}: {twice} given twice")
    log_twice = next((str(lg) for i, lg in enumerate(args.logs)
                      if any(_same_file(lg, other) for other in args.logs[:i])), None)
    if log_twice is not None:   # tab completion: the fit would weigh that log double
        raise ValueError(f"LOG {log_twice} given twice (each log once)")
    if args.starts is None:
        args.starts = 1 if getattr(base, "physical", False) else 4
    if args.out is None and not args.score_only:
        raise ValueError("--out FITTED.toml is required (or --score-only)")
    if args.out is not None and args.out.suffix != ".toml":
        raise ValueError(f"--out {args.out}: the fitted file must end in .toml")
    references = parse_references(args.reference)
    for ref in references.values():   # one at a time: the error names the one refused
        try:
            base = base.replace(**{ref.name: ref.value})
        except ParameterError as exc:
            raise ValueError(f"--reference {ref.name}={ref.value:g}: {exc}") from None
    locks = _per_log(args.lock, len(args.logs), "--lock", _lock)
    starts = _per_log(args.start, len(args.logs), "--start", _seconds)
    for path, cols, lock in zip(args.logs, columns, locks, strict=True):
        _check_lock_keeps_an_angle(path, cols, lock)
    logs = [read_log(path, base, columns=cols, lock=lock)
            for path, cols, lock in zip(args.logs, columns, locks, strict=True)]
    whole = logs
    logs = [lg.after(s) if s > 0.0 else lg for lg, s in zip(logs, starts, strict=True)]
    for lg, s in zip(logs, starts, strict=True):   # read_log held the whole log to it
        span = float(lg.t[-1] - lg.t[0])
        if s > 0.0 and span < MIN_DURATION_S:
            raise ValueError(f"{lg.path}: --start {s:g} s leaves {span:.3g} s of the log; a "
                             f"fit needs at least {MIN_DURATION_S:g} s")
    return base, logs, fit, references, list(zip(whole, logs, starts, strict=True))


def _outputs(lg) -> list[tuple[str, Any, str]]:
    """The measured outputs of a log: ``(name, values, unit)`` of each angle and speed."""
    from twin.calibration.calibrate import AXES, SPEEDS

    return ([(AXES[a], lg.y[:, a], "rad") for a in lg.measured_axes]
            + [(SPEEDS[i], lg.w[:, i], "rad/s") for i in lg.measured_speeds])


def _check_moves(full, lg, start: float) -> None:
    """``ValueError`` if no measured output of ``lg`` (``full`` from ``start`` s) changes:
    nothing to fit or score (the fit % of a constant output is undefined: ``calibrate
    --start 27`` on the pitch pulse, whose beam rests from about 25 s, printed "nan %" and
    fitted numbers the log cannot hold). A warning for each constant output of a log whose
    other outputs move."""
    import numpy as np

    outs = _outputs(lg)
    flat = [(name, y, unit) for name, y, unit in outs if float(np.ptp(y)) == 0.0]
    if not flat:
        return
    where = f"from --start {start:g} s" if start > 0.0 else "in the whole log"
    if len(flat) < len(outs):
        for name, y, unit in flat:
            sys.stderr.write(f"{PROG}: warning: {lg.path}: {name} does not move {where} "
                             f"({lg.n} samples, all {y[0]:.6g} {unit}): its fit % is "
                             "undefined (shown as —)\n")
        return
    last = []
    for _name, y, _unit in _outputs(full):
        moved = np.flatnonzero(np.diff(y) != 0.0)
        if moved.size:
            last.append(float(full.t[moved[-1] + 1]))
    hint = (f"; the log's outputs last change at t = {max(last):.3g} s: start before that"
            if last and start > 0.0 else "")
    what = ", ".join(f"{name} (all {y[0]:.6g} {unit})" for name, y, unit in flat)
    raise ValueError(f"{lg.path}: nothing moves {where}: {what} over {lg.n} samples, so "
                     f"there is nothing to fit or score{hint}")


def _check_holdout(lg, holdout: float) -> None:
    """``ValueError`` if the part of ``lg`` that ``--holdout`` leaves to the fit (its head)
    is shorter than a fit needs or does not move: ``--holdout 0.99`` on the 30 s pitch
    pulse fitted its first 0.3 s, the beam at rest before the pulse (fit "—", L = -3e-24
    "fitted", exit 0)."""
    import numpy as np

    from twin.calibration.logs import MIN_DURATION_S

    n = lg.n - int(round(holdout * lg.n))
    head = lg.head(max(n, 2))
    span = float(head.t[-1] - head.t[0])
    if span < MIN_DURATION_S:
        raise ValueError(f"{lg.path}: --holdout {holdout:g} leaves {span:.3g} s of the log to "
                         f"fit; a fit needs at least {MIN_DURATION_S:g} s")
    outs = _outputs(head)
    if outs and all(float(np.ptp(y)) == 0.0 for _name, y, _unit in outs):
        what = ", ".join(f"{name} (all {y[0]:.6g} {unit})" for name, y, unit in outs)
        raise ValueError(f"{lg.path}: --holdout {holdout:g} leaves the first {span:.3g} s to "
                         f"fit, and nothing moves there: {what}; the log moves later (a "
                         "smaller --holdout keeps some of it)")


def _check_outputs(args: argparse.Namespace) -> None:
    """Raise ``CommandError`` unless every output of ``args`` can be written and none of
    them is an input log (or another output) it would overwrite."""
    outputs = [(path, flag) for path, flag in ((args.out, "--out"),
                                                (args.summary, "--summary")) if path is not None]
    if args.report is not None:      # the report's files (twin.calibration.report)
        names = ["report.md"] + [f"{Path(p).stem}{ext}" for p in args.logs
                                 for ext in (".fit.rrd", ".angles.png")]
        outputs += [(args.report / name, "--report") for name in names]
    for i, (path, flag) in enumerate(outputs):
        clash = next((f"the LOG {log}" for log in args.logs if _same_file(path, log)), None)
        params = getattr(args, "params", None)
        if clash is None and params is not None and Path(str(params)).is_file() \
                and _same_file(path, params):
            clash = (f"the --params file {params} (the base the fit starts from; its "
                     "values would be lost)")
        clash = clash or next((f"the {other} file" for p, other in outputs[:i]
                               if other != flag and _same_file(path, p)), None)
        if clash:
            what = f"{args.report}: its {path.name}" if flag == "--report" else str(path)
            raise CommandError(f"{flag} {what} would overwrite {clash}: write it elsewhere")
    for path, flag in outputs:
        if flag != "--report":
            check_writable(path, flag)
    if args.report is not None:
        check_writable_dir(args.report, "--report")


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name one file (the same path, a symlink or a hard link)."""
    a, b = Path(a), Path(b)
    if a.resolve() == b.resolve():
        return True
    try:
        return a.samefile(b)
    except OSError:             # either does not exist (yet)
        return False


def _progress(quiet: bool, msg: str) -> None:
    if not quiet:
        sys.stderr.write(f"{PROG}: {msg}\n")


def _write_outputs(cal, args: argparse.Namespace) -> tuple[dict, list[Path]]:
    """Write the fitted file, the summary and the report of ``args``; return the summary
    and the report's files."""
    import tomli_w

    args.out.parent.mkdir(parents=True, exist_ok=True)   # each whole or not at all
    write_output(args.out, tomli_w.dumps(cal.fitted.to_dict()), "--out")   # as save()
    summary = cal.summary()
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        write_output(args.summary, json.dumps(summary, indent=2) + "\n", "--summary")
    written = []
    if args.report is not None:
        import importlib.util

        from twin.calibration.report import write_report

        if importlib.util.find_spec("matplotlib") is None:
            sys.stderr.write(f"{PROG}: note: matplotlib is not installed, so the report "
                             "has no figures (pip install 'heli2dof[figures]' adds them)\n")
        written = write_report(cal, args.report, fitted_file=args.out)
    return summary, written


def _stops_for(base, logs, say):
    """``base`` with pitch stops wide enough for the logs (a log that swings past the
    base's stops shows the rig has other ones; the twin must not stop it there).

    Each stop is judged on its own side: a base whose frame rests on its lower stop at 0
    (unit D's log frame: ``pitch_min = 0``) keeps it for a log that rises from there. A
    symmetric base (``pitch_min = -pitch_max``) is widened symmetrically."""
    import math

    import numpy as np

    seen = [lg.y[:, 0] for lg in logs if 0 in lg.measured_axes]
    hi = max((float(np.nanmax(y)) for y in seen), default=0.0)
    lo = min((float(np.nanmin(y)) for y in seen), default=0.0)
    # a rig resting on its stop presses a little into it (the twin's stop is soft too):
    # only a swing clearly past the stop says the stops are elsewhere
    slack = math.radians(STOP_SLACK_DEG)
    if hi <= base.pitch_max + slack and lo >= base.pitch_min - slack:
        return base
    cap = math.pi / 2 - 1e-3
    if base.pitch_min == -base.pitch_max:
        stop = min(max(hi, -lo) + math.radians(5.0), cap)
        top, bottom = max(base.pitch_max, stop), min(base.pitch_min, -stop)
    else:
        top = base.pitch_max if hi <= base.pitch_max + slack else min(hi + math.radians(5.0), cap)
        bottom = (base.pitch_min if lo >= base.pitch_min - slack
                  else max(lo - math.radians(5.0), -cap))
    say(f"the logs swing to {math.degrees(max(hi, -lo)):.1f} deg, past the base's pitch "
        f"stops; fitting with stops at {math.degrees(bottom):.1f}..{math.degrees(top):.1f} deg "
        "(kept in the fitted file)")
    return base.replace(pitch_min=bottom, pitch_max=top,
                        rest_pitch=min(max(base.rest_pitch, bottom), top))


def _finite_or_none(value: float) -> float | None:
    """``value``, or None for NaN (a constant output's undefined fit %: JSON's null)."""
    return value if math.isfinite(value) else None


def _score_only(base, logs, args: argparse.Namespace) -> int:
    """``--score-only``: each log's fit % per axis on ``base``, nothing fitted."""
    from twin.calibration.calibrate import AXES, SPEEDS
    from twin.calibration.fit import fit_percent
    from twin.calibration.simulate import LogSimulator

    rows = []
    for lg in logs:
        sim = LogSimulator(lg, backlash=not args.no_backlash)
        out = sim.run([base])[0]
        row = {"log": str(lg.path), "lock": lg.lock}
        for ax in lg.measured_axes:
            row[AXES[ax]] = _finite_or_none(fit_percent(lg.y[:, ax], out[:, ax]))
        for i in lg.measured_speeds:
            row[SPEEDS[i]] = _finite_or_none(fit_percent(lg.w[:, i], sim.speeds[0][:, i]))
        rows.append(row)
        fits = "  ".join(f"{k} {v:6.1f} %" if v is not None else f"{k}    — "
                         for k, v in row.items() if k not in ("log", "lock"))
        print(f"  {Path(lg.path).name:<40} {str(lg.lock):<6} {fits}")
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        try:
            write_output(args.summary, json.dumps({"params": base.name, "logs": rows},
                                                  indent=2) + "\n", "--summary")
        except CommandError as exc:
            return _error(str(exc))
    return 0


def _print(summary: dict, cal, args: argparse.Namespace, written: list[Path]) -> None:
    def pct(d: dict) -> str:
        return "  ".join(f"{k} {v:6.1f} %" if v is not None else f"{k}    — " for k, v in d.items())

    print()
    print(f"  {'logs':<22} {', '.join(summary['logs'])}")
    print(f"  {'lock':<22} {summary['lock']}")
    print(f"  {'fit (base)':<22} {pct(summary['base_fit_percent'])}")
    print(f"  {'fit (fitted)':<22} {pct(summary['fit_percent'])}")
    if summary["holdout"] is not None:
        print(f"  {'holdout fit (fitted)':<22} {pct(summary['holdout']['fit_percent'])}")
    print(f"  {'wall time':<22} {summary['wall_s']:.1f} s")
    det = cal.fit.determination
    print(f"\n  {'parameter':<14} {'base':>11} {'fitted':>11} {'budget':>9}  status")
    for name, p in summary["parameters"].items():
        status = "identified" if p["identified"] else (
            "fitted, not identified" if name in cal.fit.fitted else "held")
        budget = (f"{100 * det.budget[det.names.index(name)]:8.3g}%"
                  if det is not None and name in det.names else f"{'—':>9}")
        print(f"  {name:<14} {p['base']:11.5g} {p['value']:11.5g} {budget}  {status}")
    for tie in cal.fit.ties:
        print(f"  - {tie.describe()}")
    print(f"\nfitted parameters: {args.out}")
    if args.summary is not None:
        print(f"summary: {args.summary}")
    if written:
        print(f"report: {args.report / 'report.md'} ({len(written)} files)")
