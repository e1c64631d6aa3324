"""Held-out checks of unit F's published file: the project's own commands as an outside judge.

Issue 19 is judged on logs of real units the project does not hold. This tool asks the same
question of the logs it does hold (``../shared/data/aero``, unit F; docs/calibration.md
section 9, "Held-out checks"): every fit runs ``heli2dof calibrate`` and every score
``heli2dof calibrate --score-only`` (open-loop logs) or ``heli2dof validate`` (the closed-loop
PD log, never fitted), as subprocesses under ``nice -n 10``, one at a time. It prints each
command, then one markdown table: fit % per log and axis for every variant.

Variants (``--variants``, comma list):

- ``none``: the parameter file as it is (``--params``), scored on every log;
- ``loo-LOG``: fitted on the other open-loop logs from ``--params`` (the docs' joint
  command, one log left out), then scored on all; LOG is ``pp`` (pitch pulse), ``yp`` (yaw
  pulse), ``zf`` (zero-voltage free swing) or ``zl`` (zero-voltage spin-down);
- ``alone-LOG``: LOG alone fitted from ``--params`` (a lab's new log: a preset such as
  ``quanser-aero`` or the published file as the start), then scored on all;
- ``split-LOG``: LOG alone fitted on its first part, ``--holdout`` (default 0.5) of it kept
  out (``heli2dof calibrate --holdout``), then scored on all; rows ``LOG-first`` and
  ``LOG-tail`` are calibrate's own figures for the fitted part and the kept-out tail (the
  row ``LOG`` is the whole log, re-simulated from its start);
- ``main-LOG``: only the main rotor's constants (``MAIN_ROTOR``: its forward thrust,
  reverse/forward ratio and drag) fitted from ``--params`` on the pitch pulse and LOG
  (``--fit``), everything else held; ``main-cl`` gives the file the main rotor's drag that
  the closed-loop log's yaw balance asks (no open-loop log observes it).

``alone-cl``, ``split-cl`` and ``main-cl`` fit the closed-loop PD log as an open-loop log
of the judged kind (both axes free, both rotors driven; the applied voltages as the inputs,
columns ``time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle``). Every column
also scores that log replayed open loop (row ``cl-ol``, ``calibrate --score-only``) beside
``validate``'s closed loop (row ``cl``). Each fitted column ends with the fit's wall and
process CPU time (s) and the 1-minute load average before and after it.

The tables of docs/calibration.md section 9 were fitted from the earlier published file,
``docs/calibration/quanser-aero-unitF-equaldrag.toml`` (pass it as ``--params`` to reproduce
them); for the present published file the closed-loop log is not held out (its main-rotor
scale, x 1.3, came from that log replayed open loop).

Fits are cached in ``--work`` (by variant and base file; default ``heldout`` in the
system's temporary folder): ``--refit`` runs them again.
A single-log fit takes 2-4 min on the shared 2-core machine (the closed-loop log's 30 s
about 9 min, 170 s CPU), a three-log ``loo-*`` fit about 16 min (load 7-12); ``none``
takes under a minute. The default set takes about 8 min.

``python tools/heldout.py judged ...`` is the other check: synthetic logs of the judged kind
(2-DOF open loop, both rotors driven) written from plausible unit F files and fitted from
the preset with the README's command (``tools/heldout_judged.py``).

``python tools/heldout.py judge KIND LOG`` is the outside judge's one line per log kind
(docs/calibration.md section 9, "A held-out log of unit F or unit D: the judge's
commands"): ``unit-f`` (2-DOF open loop, both axes free) or ``unit-d`` (a pitch step, yaw
locked). It prints and runs the three ``heli2dof calibrate`` commands a judge runs: the
published file scored as it is (``--score-only``), the log fitted alone from the preset,
and the fitted file scored on the whole log; then one table of their fit %. For unit D it
adds ``--lock yaw`` and chooses the frame: the log as recorded (0 = its rest on the stop),
unless its pitch rises more than :data:`RISE_MAX` above its start (a weighted beam), which
no file's travel holds in that frame; then the log is shifted into the level frame by its
rest (``--rest``, else the body accelerometer's ``atan2(x_acc, z_acc)`` over the first
0.4 s). ``--dry-run`` prints the commands only.

Usage::

    python tools/heldout.py [--params docs/calibration/quanser-aero-unitF.toml]
        [--variants none,split-zf,split-pp,alone-cl,split-cl,main-cl] [--holdout 0.5]
        [--data ../shared/data/aero] [--work DIR] [--refit] [--json OUT.json]
    python tools/heldout.py judge {unit-f,unit-d} LOG [--columns MAP] [--weight]
        [--rest RAD] [--holdout F] [--work DIR] [--dry-run]
"""

from __future__ import annotations

import argparse
import csv
import gzip
import hashlib
import json
import math
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = ROOT / "docs" / "calibration" / "quanser-aero-unitF.toml"


@dataclass(frozen=True)
class OpenLoopLog:
    """One of unit F's open-loop logs, as docs/calibration.md section 9 fits it."""

    key: str
    file: str
    lock: str
    start: float
    columns: str
    what: str


LOGS = (
    OpenLoopLog("pp", "finn_aero_ol_pitch_pulse.csv.gz", "yaw", 0.0,
                "time=time,Vp=pitch_voltage,theta=pitch_angle", "pitch pulse (-20 V main)"),
    OpenLoopLog("yp", "finn_aero_ol_yaw_pulse.csv.gz", "none", 0.0,
                "time=time,Vy=yaw_voltage,psi=yaw_angle", "yaw pulse (+20 V tail)"),
    OpenLoopLog("zf", "finn_aero_ol_zerov_free.csv.gz", "none", 5.8,
                "time=time,theta=pitch_angle,psi=yaw_angle", "free swing (0 V, both free)"),
    OpenLoopLog("zl", "finn_aero_ol_zerov_pitchlocked.csv.gz", "pitch", 5.6,
                "time=time,psi=yaw_angle", "spin-down (0 V, pitch locked)"),
)
CL_FILE = "finn_aero_cl_nominal_pd.csv.gz"
CL_COLUMNS = ("time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,psi=yaw_angle,"
              "pitch_ref=pitch_ref,yaw_ref=yaw_ref")
#: the closed-loop PD log read as an open-loop one (the applied voltages as the inputs): the
#: judged kind's columns (both axes free, both rotors driven); row ``cl-ol`` of the table
CL_OPEN_LOOP = OpenLoopLog("cl", CL_FILE, "none", 0.0,
                           "time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,"
                           "psi=yaw_angle", "closed-loop PD, replayed open loop")
BY_KEY = {lg.key: lg for lg in (*LOGS, CL_OPEN_LOOP)}
#: ``main-LOG``: the main rotor's constants alone, fitted on the pitch pulse and LOG
MAIN_ROTOR = ("thrust_pitch", "drag_pitch", "thrust_reverse_pitch")


def default_data() -> Path:
    """``../shared/data/aero`` beside the project, or beside the worktrees' folder."""
    for p in (ROOT.parent / "shared" / "data" / "aero",
              ROOT.parent.parent / "shared" / "data" / "aero"):
        if p.is_dir():
            return p
    return ROOT.parent / "shared" / "data" / "aero"


def log_args(logs: list[OpenLoopLog], data: Path) -> list[str]:
    """calibrate's positional logs and their --lock, --start, --columns."""
    args = [str(data / lg.file) for lg in logs]
    args += ["--lock", ",".join(lg.lock for lg in logs),
             "--start", ",".join(f"{lg.start:g}" for lg in logs)]
    for lg in logs:
        args += ["--columns", lg.columns]
    return args


@dataclass(frozen=True)
class Cost:
    """What one command cost: wall and process CPU time (s, the child's user + system) and
    the machine's 1-minute load average before and after it."""

    wall_s: float
    cpu_s: float
    load: tuple[float, float]

    def cells(self) -> dict[tuple[str, str], str]:
        return {("wall", "s"): f"{self.wall_s:.0f}", ("cpu", "s"): f"{self.cpu_s:.0f}",
                ("load", "1 min"): f"{self.load[0]:.1f}-{self.load[1]:.1f}"}


def run(cmd: list[str], *, env: dict[str, str] | None = None, cwd: Path | None = None) -> Cost:
    """Run one command under ``nice -n 10``, echo it; return its :class:`Cost`."""
    print("$ " + shlex.join(cmd), flush=True)
    load0 = os.getloadavg()[0]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    res = subprocess.run(["nice", "-n", "10", *cmd], env=env, cwd=cwd, capture_output=True,
                         text=True)
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode not in (0, 1):
        sys.stderr.write(res.stdout[-2000:] + res.stderr[-4000:])
        raise SystemExit(f"failed ({res.returncode}): {shlex.join(cmd)}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return Cost(wall, cpu, (load0, os.getloadavg()[0]))


def score_open_loop(params: Path, data: Path, work: Path) -> dict[tuple[str, str], float]:
    """``calibrate --score-only`` of ``params`` on the four open-loop logs and on the
    closed-loop log replayed open loop (row ``cl-ol``: the applied voltages as inputs, the
    free re-simulation of the whole 30 s; yaw, held by feedback on the rig, drifts there
    by every steady torque error)."""
    out = work / f"score-{_tag(params)}.json"
    scored = (*LOGS, CL_OPEN_LOOP)
    run(["heli2dof", "calibrate", *log_args(list(scored), data), "--params", str(params),
         "--score-only", "--quiet", "--summary", str(out)])
    got = {}
    for lg, entry in zip(scored, json.loads(out.read_text())["logs"], strict=True):
        for axis in ("pitch", "yaw"):
            if entry.get(axis) is not None:
                got[("cl-ol" if lg is CL_OPEN_LOOP else lg.key, axis)] = float(entry[axis])
    return got


def score_closed_loop(params: Path, data: Path, work: Path) -> dict[tuple[str, str], float]:
    """``heli2dof validate`` of ``params`` on the closed-loop PD log (docs/validation.md)."""
    out = work / f"cl-{_tag(params)}.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT / "docs" / "examples"), env.get("PYTHONPATH", "")) if p)
    run(["heli2dof", "validate", str(data / CL_FILE), "--params", str(params), "--controller",
         "aero_pd_plugin:AeroPD", "--no-backlash", "--columns", CL_COLUMNS,
         "--summary", str(out)], env=env)
    axes = json.loads(out.read_text())["axes"]
    return {("cl", ax): float(axes[ax]["angle_fit_pct"]) for ax in ("pitch", "yaw")}


def _tag(path: Path) -> str:
    if not path.is_file():        # a preset's name
        return path.name
    return hashlib.sha1(path.read_bytes()).hexdigest()[:10]


def fit_logs(variant: str) -> tuple[list[OpenLoopLog], list[str]]:
    """The logs a variant fits and its extra calibrate arguments (without --holdout)."""
    kind, key = variant.split("-", 1)
    if kind == "loo":
        return [lg for lg in LOGS if lg.key != key], []
    if kind == "main":
        return [BY_KEY["pp"], BY_KEY[key]], ["--fit", ",".join(MAIN_ROTOR)]
    return [BY_KEY[key]], []


def fit(variant: str, params: Path, data: Path, work: Path, *, holdout: float,
        refit: bool) -> tuple[Path, dict, Cost | None]:
    """Run the variant's calibrate (or reuse its cached result and the cost it recorded)."""
    kind = variant.split("-", 1)[0]
    out = work / f"{variant}-{_tag(params)}.toml"
    summary = out.with_suffix(".json")
    costs = out.with_suffix(".cost.json")
    logs, extra = fit_logs(variant)
    if kind == "split":
        extra = [*extra, "--holdout", f"{holdout:g}"]
    cost = None
    if refit or not (out.exists() and summary.exists()):
        cost = run(["heli2dof", "calibrate", *log_args(logs, data), "--params", str(params),
                    *extra, "--quiet", "--out", str(out), "--summary", str(summary)])
        costs.write_text(json.dumps({"wall_s": cost.wall_s, "cpu_s": cost.cpu_s,
                                     "load": list(cost.load)}))
    else:
        print(f"# reused {out} ({variant})", flush=True)
        if costs.exists():
            c = json.loads(costs.read_text())
            cost = Cost(c["wall_s"], c["cpu_s"], tuple(c["load"]))
    return out, json.loads(summary.read_text()), cost


def variant_column(variant: str, params: Path, data: Path, work: Path, *, holdout: float,
                   refit: bool) -> dict[tuple[str, str], float | str]:
    """One fitted variant's column: every log scored, what its fit did not see in italics."""
    kind, key = variant.split("-", 1)
    fitted, summary, cost = fit(variant, params, data, work, holdout=holdout, refit=refit)
    seen = {lg.key for lg in fit_logs(variant)[0]}

    def mark(row: str, v: float) -> float | str:
        return v if row.split("-")[0] in seen else f"*{v:.1f}*"

    col: dict[tuple[str, str], float | str] = {}
    col.update({k: mark(k[0], v) for k, v in score_open_loop(fitted, data, work).items()})
    col.update({k: mark(k[0], v) for k, v in score_closed_loop(fitted, data, work).items()})
    if kind == "split":
        for ax, v in (summary.get("fit_percent") or {}).items():
            col[(key + "-first", ax)] = v
        tail = summary.get("holdout") or {}
        for ax, v in (tail.get("fit_percent") or {}).items():
            col[(key + "-tail", ax)] = f"*{v:.1f}*" if v is not None else "-"
        # (a tail that holds still, as the closed loop's, has almost no variance: its fit %
        # says little, its RMS error in mrad what the drift is)
        for ax, v in (tail.get("rms_error_rad") or {}).items():
            col[(key + "-tail", ax + " RMS mrad")] = f"*{1e3 * v:.1f}*"
    if cost is not None:
        col.update(cost.cells())
    return col


#: The judge's column maps, README.md's ``C2`` and ``C1``: a 2-DOF log of unit F (the yaw in
#: rad: a slip ring's may turn more than five times, which an undeclared column is refused
#: for as degrees) and a pitch step of unit D with its tachometer.
UNIT_F_COLUMNS = ("time=time,Vp=pitch_voltage,Vy=yaw_voltage,theta=pitch_angle,"
                  "psi=yaw_angle:rad")
UNIT_D_COLUMNS = "time=time,Vp=pitch_voltage,theta=pitch_angle,wp=m0_speed_rad_s"
CALIBRATION = ROOT / "docs" / "calibration"
UNIT_D = CALIBRATION / "quanser-aero2-unitD.toml"
UNIT_D_WEIGHT = CALIBRATION / "quanser-aero2-unitD-weight.toml"
#: Each kind: the published file it is scored with, the preset it is fitted from, the lock,
#: its column map and issue 19's bar per axis (%).
JUDGE_KINDS = {
    "unit-f": (PUBLISHED, "quanser-aero", "none", UNIT_F_COLUMNS, {"pitch": 85.0, "yaw": 85.0}),
    "unit-d": (UNIT_D, "quanser-aero2", "yaw", UNIT_D_COLUMNS, {"pitch": 92.0}),
}
#: A unit D log whose pitch rises more than this (rad) above its first sample leaves the
#: preset's travel (+-1.1 rad) in its own frame (0 = its rest on the stop): the 11.74 g log
#: rises 1.85 rad. It is then read in the level frame, shifted by its rest.
RISE_MAX = 1.1
#: The first seconds over which the body accelerometer gives a unit D log's rest from level.
REST_WINDOW_S = 0.4
#: Where the 8 V log's beam rests, from level (rad, its accelerometer): the frame and the
#: gravity of ``quanser-aero2-unitD.toml``. A log resting further than :data:`REST_TOL` from
#: it is another stop or pose, which that file's gravity does not hold.
UNIT_D_REST = -0.844
REST_TOL = 0.05


def _csv_columns(path: Path, names: list[str]) -> dict[str, list[float]]:
    """The named columns of a CSV log (plain or ``.gz``) by header name."""
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    with opener(path, "rt", newline="", encoding="utf-8-sig") as fh:
        rows = csv.reader(fh)
        header = [h.strip() for h in next(rows)]
        missing = [n for n in names if n not in header]
        if missing:
            raise SystemExit(f"{path}: no column {', '.join(missing)} (header: {header})")
        idx = [header.index(n) for n in names]
        out: dict[str, list[float]] = {n: [] for n in names}
        for row in rows:
            if row:
                for n, i in zip(names, idx, strict=True):
                    out[n].append(float(row[i]))
    return out


def _role(columns: str, role: str) -> str | None:
    """The spec of ``role`` in a column map (``theta=-pitch_angle:deg`` -> ``-pitch_angle:deg``)."""
    for item in columns.split(","):
        key, _, spec = item.partition("=")
        if key.strip() == role:
            return spec.strip()
    return None


def rest_from_level(path: Path) -> float:
    """A unit D log's rest from level (rad): the body accelerometer's ``atan2(x_acc, z_acc)``
    averaged over its first :data:`REST_WINDOW_S` (PROVENANCE.md; -1.094 on the 11.74 g log,
    -0.844 on the 8 V one)."""
    got = _csv_columns(path, ["time", "x_acc", "z_acc"])
    t0 = got["time"][0]
    pairs = [(x, z) for t, x, z in zip(got["time"], got["x_acc"], got["z_acc"], strict=True)
             if t - t0 <= REST_WINDOW_S]
    return sum(math.atan2(x, z) for x, z in pairs) / len(pairs)


def _has_accelerometer(path: Path) -> bool:
    opener = gzip.open if path.name.lower().endswith(".gz") else open
    with opener(path, "rt", newline="", encoding="utf-8-sig") as fh:
        header = {h.strip() for h in next(csv.reader(fh))}
    return {"x_acc", "z_acc"} <= header


def shifted(columns: str, offset: float) -> str:
    """``columns`` with the pitch read ``offset`` rad further (``theta=COL@OFFSET``)."""
    spec = _role(columns, "theta")
    if spec is None or "@" in spec:
        raise SystemExit(f"--columns {columns!r}: give theta=COLUMN without an @OFFSET here")
    return columns.replace(f"theta={spec}", f"theta={spec}@{offset:.3f}", 1)


def pitch_rise(path: Path, columns: str) -> float:
    """How far (rad) the log's pitch rises above its first sample, in its own frame."""
    spec = _role(columns, "theta") or ""
    name = spec.lstrip("-").split(":")[0].split("@")[0]
    theta = _csv_columns(path, [name])[name]
    k = (-1.0 if spec.startswith("-") else 1.0) * (math.pi / 180.0 if ":deg" in spec else 1.0)
    return max(k * v for v in theta) - k * theta[0]


def judge_commands(kind: str, log: Path, work: Path, *, columns: str | None = None,
                   weight: bool = False, rest: float | None = None,
                   holdout: float | None = None) -> tuple[list[tuple[str, list[str], Path]],
                                                          list[str]]:
    """The judge's commands for one log, (what, argv, summary path) each, and the notes on
    what was chosen (a frame shift, a score left out)."""
    published, preset, lock, default_cols, _ = JUDGE_KINDS[kind]
    cols = columns or default_cols
    lock_args = [] if lock == "none" else ["--lock", lock]
    score_cols: str | None = cols
    fit_cols, notes = cols, []
    theta = _role(cols, "theta") or ""
    if kind == "unit-d" and theta and "@" not in theta:
        rise = pitch_rise(log, cols)
        leaves = rise > RISE_MAX
        if weight or leaves:
            offset = rest if rest is not None else rest_from_level(log)
            notes.append(f"rest from level {offset:.3f} rad ("
                         f"{'--rest' if rest is not None else 'accelerometer'}); the pitch "
                         f"rises {rise:.3f} rad above its start")
            fit_cols = shifted(cols, offset) if leaves else cols
            score_cols = shifted(cols, offset) if weight else None
            published = UNIT_D_WEIGHT if weight else published
        elif _has_accelerometer(log) and abs(rest_from_level(log) - UNIT_D_REST) > REST_TOL:
            notes.append(f"the beam rests {rest_from_level(log):.3f} rad from level, not at "
                         f"the {UNIT_D_REST:g} rad of {_shown(UNIT_D)}'s frame: that file's "
                         "gravity is not this rest's; the fit from the preset is the figure")
        if score_cols is None:
            notes.append(f"not scored with {_shown(UNIT_D)}: the pitch rises {rise:.3f} rad, "
                         f"beyond {RISE_MAX:g} rad, a beam with a weight; --weight scores it "
                         f"with {_shown(UNIT_D_WEIGHT)} (the 11.74 g weight's moment)")
    stem = log.name.split(".")[0]
    fitted = work / f"{stem}-fit.toml"
    cmds = [] if score_cols is None else [
        ("published file, no fit", ["heli2dof", "calibrate", str(log), "--params",
                                    _shown(published), *lock_args, "--columns", score_cols,
                                    "--score-only"], work / f"{stem}-score.json")]
    part = f", its first {1 - holdout:g}" if holdout else ""
    cmds.append((f"fitted alone from {preset}{part}",
                 ["heli2dof", "calibrate", str(log), "--params", preset, *lock_args,
                  "--columns", fit_cols, *(["--holdout", f"{holdout:g}"] if holdout else []),
                  "--out", str(fitted)], work / f"{stem}-fit.json"))
    cmds.append(("the fitted file, whole log",
                 ["heli2dof", "calibrate", str(log), "--params", str(fitted), *lock_args,
                  "--columns", fit_cols, "--score-only"], work / f"{stem}-refit.json"))
    return cmds, notes


def _shown(path: Path) -> str:
    """A project file as a judge types it (relative to the project), else as given."""
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def _judged_figures(summary: dict) -> dict[str, float]:
    """Fit % per axis from a calibrate summary: a score-only run's first log, a fit's own."""
    if summary.get("fit_percent"):
        return {k: float(v) for k, v in summary["fit_percent"].items() if v is not None}
    entry = summary["logs"][0]
    return {k: float(entry[k]) for k in ("pitch", "yaw", "wp", "wy") if entry.get(k) is not None}


def judge_main(argv: list[str]) -> int:
    """``python tools/heldout.py judge {unit-f,unit-d} LOG``: the judge's commands, run."""
    ap = argparse.ArgumentParser(prog="heldout.py judge", description=judge_main.__doc__)
    ap.add_argument("kind", choices=sorted(JUDGE_KINDS))
    ap.add_argument("log", type=Path)
    ap.add_argument("--columns", default=None, help="the log's column map (default: README's)")
    ap.add_argument("--weight", action="store_true",
                    help="unit D with the 11.74 g weight: scored with the -weight file")
    ap.add_argument("--rest", type=float, default=None,
                    help="unit D: the log's rest from level (rad), if it has no accelerometer")
    ap.add_argument("--holdout", type=float, default=None, help="fit the first 1 - F only")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "heldout-judge")
    ap.add_argument("--dry-run", action="store_true", help="print the commands only")
    a = ap.parse_args(argv)
    if not a.log.is_file():
        ap.error(f"{a.log}: no such log")
    a.work = a.work.resolve()
    a.work.mkdir(parents=True, exist_ok=True)
    # the commands run in the project's folder (the published files' paths as the docs write
    # them), so the log is named by its absolute path
    cmds, notes = judge_commands(a.kind, a.log.resolve(), a.work, columns=a.columns,
                                 weight=a.weight, rest=a.rest, holdout=a.holdout)
    for note in notes:
        print("# " + note)
    if a.dry_run:
        for _, cmd, _ in cmds:
            print(shlex.join(cmd))
        return 0
    goal = JUDGE_KINDS[a.kind][4]
    rows = []
    for what, cmd, summary in cmds:
        cost = run([*cmd, "--quiet", "--summary", str(summary)], cwd=ROOT)
        rows.append((what, _judged_figures(json.loads(summary.read_text())), cost))
    print(f"\n| {a.log.name} | " + " | ".join(goal) + " | other | wall / CPU (s) | load |")
    print("|---|" + "---:|" * (len(goal) + 2) + "---|")
    for what, got, cost in rows:
        cells = [f"{got[ax]:.1f}" if ax in got else "-" for ax in goal]
        other = ", ".join(f"{k} {v:.1f}" for k, v in got.items() if k not in goal)
        print(f"| {what} | " + " | ".join(cells) + f" | {other} | {cost.wall_s:.0f} / "
              f"{cost.cpu_s:.0f} | {cost.load[0]:.1f}-{cost.load[1]:.1f} |")
    print("(fit % = 100 (1 - |y - y_hat| / |y - mean y|), free re-simulation from the log's "
          "start; issue 19's bar: " + ", ".join(f"{k} {v:g} %" for k, v in goal.items()) + ")")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["judge"]:       # one held-out log of unit F or unit D, the judge's way
        return judge_main(argv[1:])
    if argv[:1] == ["judged"]:      # the judged kind, synthetic (tools/heldout_judged.py)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import heldout_judged

        return heldout_judged.main(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=PUBLISHED,
                    help="the file to judge, and the start of every fit")
    ap.add_argument("--variants", default="none,split-zf,split-pp")
    ap.add_argument("--holdout", type=float, default=0.5, help="split-*: tail kept out")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "heldout")
    ap.add_argument("--refit", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the table as JSON")
    a = ap.parse_args(argv)
    data = a.data or default_data()
    if not (data / CL_FILE).exists():
        print(f"no unit F logs in {data}", file=sys.stderr)
        return 2
    a.work.mkdir(parents=True, exist_ok=True)
    params = a.params.resolve() if a.params.is_file() else a.params
    columns: dict[str, dict[tuple[str, str], float | str]] = {}
    for variant in a.variants.split(","):
        if variant == "none":
            col: dict[tuple[str, str], float | str] = {}
            col.update(score_open_loop(params, data, a.work))
            col.update(score_closed_loop(params, data, a.work))
            columns[variant] = col
            continue
        kind, key = variant.split("-", 1)
        if kind not in ("loo", "split", "alone", "main") or key not in BY_KEY or (
                kind == "loo" and key == CL_OPEN_LOOP.key) or (kind == "main" and key == "pp"):
            ap.error(f"unknown variant {variant!r}")
        columns[variant] = variant_column(variant, params, data, a.work,
                                          holdout=a.holdout, refit=a.refit)
    _print_table(columns)
    if a.json:
        a.json.write_text(json.dumps({v: {f"{k[0]}/{k[1]}": x for k, x in c.items()}
                                      for v, c in columns.items()}, indent=1))
    return 0


def _print_table(columns: dict[str, dict]) -> None:
    rows: list[tuple[str, str]] = []
    for c in columns.values():
        rows += [k for k in c if k not in rows]
    order = {k: i for i, k in enumerate(["pp", "yp", "zf", "zl", "cl"])}
    rows.sort(key=lambda k: (k[0] in ("wall", "cpu", "load"),
                             order.get(k[0].split("-")[0], 9), k[0], k[1]))
    print("\n| log | axis | " + " | ".join(columns) + " |")
    print("|---|---|" + "---:|" * len(columns))
    for k in rows:
        cells = []
        for c in columns.values():
            v = c.get(k, "")
            cells.append(f"{v:.1f}" if isinstance(v, float) else str(v))
        print(f"| {k[0]} | {k[1]} | " + " | ".join(cells) + " |")
    print("(*italic*: held out of that variant's fit; cl: heli2dof validate, the lab's PD law "
          "closing the loop; cl-ol: the same log replayed open loop, calibrate --score-only)")


if __name__ == "__main__":
    raise SystemExit(main())
